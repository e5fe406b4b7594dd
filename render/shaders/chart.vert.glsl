/* The colour chart: flat patches on a card facing the camera, drawn by the
 * same fragment shader (material code 10: albedo = u_chart_col). */
layout(location = 0) in vec3 a_pos;
uniform mat4 u_model_view;
uniform mat4 u_proj;
out vec3 v_p;
out vec3 v_n;
centroid out vec2 v_uv;
out vec4 v_surf;
out vec2 v_occ;
out vec3 v_rest;
centroid out vec2 v_bs0;
centroid out vec2 v_bsd;
void main() {
    v_bs0 = vec2(0.0);
    v_bsd = vec2(0.0);
    vec4 pv = u_model_view * vec4(a_pos, 1.0);
    v_p = pv.xyz;
    v_n = mat3(u_model_view) * vec3(0.0, 0.0, 1.0);
    v_uv = vec2(0.0);
    v_surf = vec4(0.35, 0.0, 10.0, 0.0); /* matte card: no specular */
    v_occ = vec2(1.0);
    v_rest = a_pos;
    gl_Position = u_proj * pv;
}
