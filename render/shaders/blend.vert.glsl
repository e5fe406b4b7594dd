/* Step 1: blend shapes, one transform-feedback pass per RND_SHAPES_PER_PASS
 * active shapes. Input positions are the base pose (first pass) or the
 * previous pass's output; deltas are dense per shape in a buffer texture
 * (shape s, vertex v at s*u_nverts + v). Only the active shapes are listed,
 * so zero weights cost nothing. */
uniform BUF_F u_src;
uniform BUF_F u_deltas;
uniform int u_nverts;
uniform int u_count;
uniform int u_shape[64];
uniform float u_weight[64];
out vec4 v_pos;
void main() {
    int v = gl_VertexID;
    vec3 p = BUF_FETCH(u_src, v).xyz;
    for (int i = 0; i < u_count; i++)
        p += u_weight[i] * BUF_FETCH(u_deltas, u_shape[i] * u_nverts + v).xyz;
    v_pos = vec4(p, 1.0);
}
