/* 4x MSAA resolve of the three targets: each is averaged over the samples
 * the surface covers (alpha of diffuse > 0), so a silhouette pixel keeps
 * the surface's depth for the SSS and its colours, and albedo's alpha
 * carries the coverage the composite blends the background with. */
uniform sampler2DMS u_d;
uniform sampler2DMS u_a;
uniform sampler2DMS u_s;
uniform int u_samples;
layout(location = 0) out vec4 o_diffuse;
layout(location = 1) out vec4 o_albedo;
layout(location = 2) out vec4 o_spec;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 d = vec4(0.0), a = vec4(0.0), s = vec4(0.0);
    float n = 0.0;
    for (int i = 0; i < u_samples; i++) {
        vec4 di = texelFetch(u_d, p, i);
        if (di.a <= 0.0) continue;
        d += di;
        a += texelFetch(u_a, p, i);
        s += texelFetch(u_s, p, i);
        n += 1.0;
    }
    if (n == 0.0) { o_diffuse = vec4(0.0); o_albedo = vec4(0.0); o_spec = vec4(0.0); return; }
    o_diffuse = d / n;
    o_albedo = vec4(a.rgb / n, n / float(u_samples));
    o_spec = s / n;
}
