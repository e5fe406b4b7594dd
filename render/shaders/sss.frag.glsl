/* Screen-space separable SSS (after Jimenez et al. 2009/2015), one 1-D
 * pass per direction over the diffuse irradiance only. The kernel is the
 * sum-of-Gaussians skin profile (d'Eon et al. 2007), normalised per
 * channel so it moves light without tinting it (colourless skin, the
 * paper's choice: the colour comes from the albedo after scattering).
 * Offsets are millimetres on the skin, turned into pixels by the depth:
 * px = mm * 1e-3 * focal / depth. Samples that jump in depth (another
 * surface, the background) fall back to the centre value. */
uniform sampler2D u_src;
uniform vec2 u_dir;
uniform vec2 u_size;
uniform float u_focal;
uniform float u_width;
uniform int u_n;
uniform vec4 u_kernel[33]; /* rgb weight, offset in mm */
out vec4 o;
void main() {
    vec4 c = texelFetch(u_src, ivec2(gl_FragCoord.xy), 0);
    if (c.a <= 0.0) { o = c; return; }
    float px_per_mm = u_width * 1e-3 * u_focal / c.a;
    vec3 acc = c.rgb * u_kernel[0].rgb;
    for (int i = 1; i < u_n; i++) {
        vec2 at = (gl_FragCoord.xy + u_dir * (u_kernel[i].a * px_per_mm)) / u_size;
        vec4 s = texture(u_src, at);
        float t = s.a <= 0.0 ? 1.0 : clamp(abs(s.a - c.a) / 0.005, 0.0, 1.0);
        acc += mix(s.rgb, c.rgb, t) * u_kernel[i].rgb;
    }
    o = vec4(acc, c.a);
}
