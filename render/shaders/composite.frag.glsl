/* Composite diffuse*albedo + specular, tone map, sRGB encoding, blended
 * over the background by coverage. The default tone map is Khronos PBR
 * Neutral (identity below 0.76 apart from a small black offset, then a
 * hue-keeping highlight roll-off), so base colours reach the display as
 * they are. Its black offset (F90 = 0.04 in the Khronos curve) removes the
 * 4 % Fresnel floor a PBR shader adds everywhere; this renderer's specular
 * adds none away from highlights, so u_f90 is 0 here (with 0.04 lit skin
 * lost 5 L* against its albedo); Hable's filmic curve (white point 11.2) is the alternative.
 * u_show 1 writes the albedo alone (the colour the skin model gives), 2
 * the specular occlusion (white: none). */
uniform sampler2D u_diffuse;
uniform sampler2D u_albedo;
uniform sampler2D u_spec;
uniform int u_use_spec;
uniform float u_exposure;
uniform int u_tonemap; /* 0 neutral, 1 filmic */
uniform int u_show;
uniform float u_f90;
uniform vec3 u_bg;
out vec4 o;
vec3 hable(vec3 x) {
    const float A = 0.15, B = 0.50, C = 0.10, D = 0.20, E = 0.02, F = 0.30;
    return ((x * (A * x + C * B) + D * E) / (x * (A * x + B) + D * F)) - E / F;
}
vec3 neutral(vec3 c) {
    float f90 = u_f90, start = 0.8 - f90;
    const float desat = 0.15;
    float x = min(c.r, min(c.g, c.b));
    float off = x < 2.0 * f90 ? x - x * x / (4.0 * max(f90, 1e-6)) : f90;
    c -= off;
    float peak = max(c.r, max(c.g, c.b));
    if (peak < start) return c;
    float d = 1.0 - start;
    float np = 1.0 - d * d / (peak + d - start);
    c *= np / peak;
    float g = 1.0 - 1.0 / (desat * (peak - np) + 1.0);
    return mix(c, vec3(np), g);
}
vec3 srgb(vec3 c) {
    c = clamp(c, 0.0, 1.0);
    vec3 lo = c * 12.92;
    vec3 hi = 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055;
    return mix(hi, lo, vec3(lessThanEqual(c, vec3(0.0031308))));
}
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 d = texelFetch(u_diffuse, p, 0);
    vec4 a = texelFetch(u_albedo, p, 0);
    if (d.a <= 0.0 || a.a <= 0.0) { o = vec4(u_bg, 1.0); return; }
    vec3 t;
    if (u_show == 1) {
        t = a.rgb;
    } else if (u_show == 2) {
        t = vec3(texelFetch(u_spec, p, 0).a);
    } else {
        vec3 c = d.rgb * a.rgb;
        if (u_use_spec != 0) c += texelFetch(u_spec, p, 0).rgb;
        c *= u_exposure;
        t = u_tonemap == 1 ? hable(2.0 * c) / hable(vec3(11.2)) : neutral(c);
    }
    o = vec4(mix(u_bg, srgb(t), clamp(a.a, 0.0, 1.0)), 1.0);
}
