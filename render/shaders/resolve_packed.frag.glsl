/* Resolve of the packed G buffer: the same averages over the covered
 * samples as resolve.frag.glsl (covered: a view depth above 0). */
uniform usampler2DMS u_g;
uniform sampler2DMS u_depth;
uniform vec2 u_proj_z; /* proj[10], proj[14]: view depth = p14 / (z_ndc + p10) */
uniform int u_samples;
layout(location = 0) out vec4 o_diffuse;
layout(location = 1) out vec4 o_albedo;
layout(location = 2) out vec4 o_spec;
vec3 unorm10x3(uint u) {
    return vec3(float(u & 0x3FFu), float((u >> 10) & 0x3FFu), float((u >> 20) & 0x3FFu)) / 1023.0;
}
vec3 r11g11b10(uint u) {
    return vec3(unpackHalf2x16((u & 0x7FFu) << 4).x, unpackHalf2x16(((u >> 11) & 0x7FFu) << 4).x,
                unpackHalf2x16(((u >> 22) & 0x3FFu) << 5).x);
}
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 d = vec4(0.0);
    vec3 a = vec3(0.0), s = vec3(0.0);
    float n = 0.0, o = 0.0;
    for (int i = 0; i < u_samples; i++) {
        float z = texelFetch(u_depth, p, i).r;
        if (z >= 1.0) continue; /* the clear value: not covered */
        uvec4 g = texelFetch(u_g, p, i);
        vec2 bo = unpackHalf2x16(g.y);
        d += vec4(unpackHalf2x16(g.x), bo.x, u_proj_z.y / (2.0 * z - 1.0 + u_proj_z.x));
        o += bo.y;
        vec3 ai = unorm10x3(g.z);
        a += ai * ai;
        s += r11g11b10(g.w);
        n += 1.0;
    }
    if (n == 0.0) { o_diffuse = vec4(0.0); o_albedo = vec4(0.0); o_spec = vec4(0.0); return; }
    o_diffuse = d / n;
    o_albedo = vec4(a / n, n / float(u_samples));
    o_spec = vec4(s / n, o / n);
}
