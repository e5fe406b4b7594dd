/* UV-space mode: one fragment per map texel (x, y) = row y of the map, so
 * the readback lines up with rig_eval's output. Hn, H0, Cm are fetched
 * exactly; the basis is upsampled with explicit bilinear weights at
 * u = (x + 0.5)*Bw/W - 0.5 (MODEL.md section 3) in full float precision,
 * because hardware filtering keeps only 8 fractional bits of the weight. */
uniform sampler2D u_hn;
uniform sampler2D u_h0;
uniform sampler2D u_cm;
uniform sampler2D u_basis;
uniform sampler2D u_lut;
uniform ivec2 u_size;
uniform ivec2 u_bsize;
uniform int u_rig;
uniform float u_g;
uniform int u_content;
uniform int u_y0; /* first map row of this band */
out vec4 o;
vec2 basis_at(ivec2 p) {
    vec2 uv = (vec2(p) + 0.5) * vec2(u_bsize) / vec2(u_size) - 0.5;
    vec2 f0 = floor(uv);
    vec2 fr = uv - f0;
    ivec2 lo = clamp(ivec2(f0), ivec2(0), u_bsize - 1);
    ivec2 hi = clamp(ivec2(f0) + 1, ivec2(0), u_bsize - 1);
    vec2 a = texelFetch(u_basis, ivec2(lo.x, lo.y), 0).rg;
    vec2 b = texelFetch(u_basis, ivec2(hi.x, lo.y), 0).rg;
    vec2 c = texelFetch(u_basis, ivec2(lo.x, hi.y), 0).rg;
    vec2 d = texelFetch(u_basis, ivec2(hi.x, hi.y), 0).rg;
    vec2 top = a + (b - a) * fr.x;
    vec2 bot = c + (d - c) * fr.x;
    return top + (bot - top) * fr.y;
}
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) + ivec2(0, u_y0);
    float hn = texelFetch(u_hn, p, 0).r;
    float h = hn;
    if (u_rig != 0) {
        vec2 bs = basis_at(p);
        h = u_g * max(0.0, hn + bs.x + texelFetch(u_h0, p, 0).r * bs.y);
    }
    if (u_content == 1) { o = vec4(h, 0.0, 0.0, 1.0); return; }
    float cm = texelFetch(u_cm, p, 0).r;
    vec2 luv = clamp(vec2(pow(max(cm, 0.0) / 0.5, 1.0 / 3.0), pow(max(h, 0.0) / 0.32, 1.0 / 3.0)), 0.0, 1.0);
    o = vec4(texture(u_lut, luv).rgb, 1.0);
}
