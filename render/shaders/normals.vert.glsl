/* Normals, one transform-feedback pass per head and frame after the
 * blend: recomputed from the blended positions of the triangles around
 * each vertex on the welded surface (area-weighted), so seams and the
 * face/neck boundary stay smooth. Done here once per vertex rather than in
 * face.vert.glsl, which runs for every draw (front and back faces) and for
 * a vertex again in every batch of indices that uses it. */
uniform BUF_F u_pos;
uniform BUF_I u_adj_range;
uniform BUF_I u_adj_tris;
out vec4 v_nrm;
void main() {
    int v = gl_VertexID;
    ivec2 r = BUF_FETCH(u_adj_range, v).xy;
    vec3 n = vec3(0.0);
    for (int j = 0; j < r.y; j++) {
        ivec4 t = BUF_FETCH(u_adj_tris, r.x + j);
        vec3 a = BUF_FETCH(u_pos, t.x).xyz;
        vec3 b = BUF_FETCH(u_pos, t.y).xyz;
        vec3 c = BUF_FETCH(u_pos, t.z).xyz;
        n += cross(b - a, c - a);
    }
    float len = length(n);
    v_nrm = vec4(len > 0.0 ? n / len : vec3(0.0, 0.0, 1.0), 0.0);
}
