/* The face: positions from the blended buffer, normals from
 * normals.vert.glsl.
 * The rig's basis sum (sum w*db, sum w*ds, low-frequency at BwxBh) comes per
 * vertex as one attribute, computed on the CPU once per state
 * (subject_gpu.c: vertex_basis), and is interpolated: on llvmpipe a second
 * bilinear fetch in every fragment cost 3-7 % of the frame. Plain linear
 * interpolation missed blush-sized detail on the larger triangles (up to
 * ~0.03 of the UV tile); for sum w*db each vertex therefore passes its
 * first-order Taylor expansion as f - g*uv/2 and g/2, and the fragment
 * adds (interpolated g/2)*uv: the mean of the linear interpolant and the
 * blended Taylor expansions, whose second-order errors cancel (exact for
 * a quadratic). sum w*ds, scaled by the small H0, is interpolated plainly.
 * Centroid sampling keeps an MSAA edge pixel from extrapolating them.
 * RIG_MODE 2 fetches the basis per fragment instead (the reference;
 * docs/RENDER.md compares the two); RIG_MODE 0 has no rig (the benchmark's
 * baseline).
 * The eyes and mouth parts live in the same buffers (welded among
 * themselves only), so one blend pass moves skin and parts together. */
layout(location = 0) in vec2 a_uv;
layout(location = 1) in vec4 a_surf; /* roughness, specular scale, material code, fill weight */
layout(location = 2) in vec2 a_occ; /* diffuse occlusion, specular occlusion */
layout(location = 3) in vec4 a_bs; /* the basis sum per vertex (subject_gpu.c: vertex_basis) */
uniform BUF_F u_pos;
uniform BUF_F u_nrm; /* normals.vert.glsl's output */
uniform BUF_F u_rest;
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
    int v = gl_VertexID;
#if RIG_MODE == 1
    v_bs0 = a_bs.xy;
    v_bsd = a_bs.zw;
#else
    v_bs0 = vec2(0.0);
    v_bsd = vec2(0.0);
#endif
    vec3 p = BUF_FETCH(u_pos, v).xyz;
    vec3 n = BUF_FETCH(u_nrm, v).xyz;
    vec4 pv = u_model_view * vec4(p, 1.0);
    v_p = pv.xyz;
    v_n = mat3(u_model_view) * n;
    v_uv = a_uv;
    v_surf = a_surf;
    v_occ = a_occ;
    v_rest = BUF_FETCH(u_rest, v).xyz;
    gl_Position = u_proj * pv;
}
