/* Steps 2-4 into three render targets: diffuse irradiance (alpha = view
 * depth), albedo (post-scatter texturing: never blurred; alpha = coverage),
 * specular. Material codes (v_surf.z): 0 skin of the back of the head, 1
 * skin with the subject's maps, 2.. the eyes and mouth parts, 10 chart. */
in vec3 v_p;
in vec3 v_n;
centroid in vec2 v_uv;
in vec4 v_surf;
in vec2 v_occ;
in vec3 v_rest;
centroid in vec2 v_bs0;
centroid in vec2 v_bsd;
#ifdef PACKED
/* The multisampled G buffer in one RGBA32UI target (the compile-time
 * PACKED variant of this shader): llvmpipe's multisampled cost grows
 * with the number of colour targets each sample is stored to, so the
 * three are packed into one. Diffuse irradiance and the specular
 * occlusion stay halves as in the RGBA16F targets; albedo (in [0, 1]) is
 * 10 bits per channel after a square root (steps of 0.2 % at 0.3, far
 * below one 8-bit output level); specular is packed like R11G11B10F
 * (rounded halves with 6/6/5 mantissa bits); the view depth comes from
 * the depth buffer in the resolve. */
layout(location = 0) out uvec4 o_g;
uint unorm10x3(vec3 c) {
    uvec3 q = uvec3(round(clamp(c, 0.0, 1.0) * 1023.0));
    return q.r | (q.g << 10) | (q.b << 20);
}
uint r11g11b10(vec3 c) {
    c = clamp(c, 0.0, 65000.0);
    uint r = ((packHalf2x16(vec2(c.r, 0.0)) & 0x7FFFu) + 8u) >> 4;
    uint g = ((packHalf2x16(vec2(c.g, 0.0)) & 0x7FFFu) + 8u) >> 4;
    uint b = ((packHalf2x16(vec2(c.b, 0.0)) & 0x7FFFu) + 16u) >> 5;
    return min(r, 0x7BFu) | (min(g, 0x7BFu) << 11) | (min(b, 0x3DFu) << 22);
}
#else
layout(location = 0) out vec4 o_diffuse;
layout(location = 1) out vec4 o_albedo;
layout(location = 2) out vec4 o_spec;
#endif
uniform sampler2D u_hnh0; /* RG32F: Hn, H0 */
uniform sampler2D u_cm;
uniform sampler2D u_basis;
uniform sampler2D u_lut;
uniform float u_g;
uniform vec4 u_back; /* far back of the head: mean Hn, mean Cm, mean sum w*db, mean H0*sum w*ds */
uniform int u_spec;
uniform vec3 u_light_dir[3];
uniform vec3 u_light_col[3];
uniform vec3 u_sky; /* hemispherical ambient: from above */
uniform vec3 u_ground; /* and from below */
uniform vec3 u_up; /* the head's up axis in view space */
uniform vec3 u_mat[11]; /* linear base colour per material code */
uniform vec4 u_eye_c[2]; /* eye centre (rest, metres), cos(iris half-angle) */
uniform vec4 u_eye_g[2]; /* gaze axis at rest, cos(pupil half-angle) */
uniform vec3 u_iris;
uniform vec3 u_pupil;
uniform vec3 u_chart_col;
const float PI = 3.14159265;
float hem(vec2 uv) {
    vec2 hh = texture(u_hnh0, uv).rg;
#if RIG_MODE == 0 /* Hn as a static texture: the benchmark's baseline */
    return hh.x;
#else
#if RIG_MODE == 2
    vec2 bs = texture(u_basis, uv).rg;
#else
    vec2 bs = vec2(v_bs0.x + dot(v_bsd, uv), v_bs0.y);
#endif
    return u_g * max(0.0, hh.x + bs.x + hh.y * bs.y);
#endif
}
vec3 skin(float h, float cm) {
    vec2 luv = clamp(vec2(pow(max(cm, 0.0) / 0.5, 1.0 / 3.0), pow(max(h, 0.0) / 0.32, 1.0 / 3.0)), 0.0, 1.0);
    return texture(u_lut, luv).rgb;
}
void main() {
    vec3 N = normalize(v_n);
    vec3 V = normalize(-v_p);
    if (dot(N, V) < 0.0) N = -N;
    int code = int(v_surf.z + 0.5);
    /* With MSAA a varying is taken at the pixel centre, which may lie
     * outside a partly covered triangle: clamp what must stay in [0, 1]. */
    vec2 occ = clamp(v_occ, 0.0, 1.0);
    float fill = clamp(v_surf.w, 0.0, 1.0);
    vec3 albedo;
    /* llvmpipe runs every side of a branch whose lanes differ, under a
     * mask: the face and the back of the head share one hemoglobin and
     * melanin lookup and one skin() (fill is 0 on the face), rather than
     * each paying for its own. */
    if (code <= 1) {
        /* The back of the head continues the face's boundary values (v_uv is
         * the nearest boundary point's face UV) and fades to the state's mean
         * over a few centimetres: no step where the face chart ends. */
#if RIG_MODE == 0
        float hm = u_back.x;
#else
        float hm = u_g * max(0.0, u_back.x + u_back.z + u_back.w);
#endif
        float f = code == 0 ? fill : 0.0;
        float h = mix(hem(v_uv), hm, f);
        float cm = mix(texture(u_cm, v_uv).r, u_back.y, f);
        albedo = skin(h, cm);
    } else if (code == 8 || code == 9) {
        /* Sclera, iris and pupil from the angle to the gaze axis at rest, so
         * the pattern turns with the eyeball; edges a little soft, the iris
         * darker at its rim (the limbal ring) and streaked radially. */
        int e = code - 8;
        vec3 d = normalize(v_rest - u_eye_c[e].xyz);
        float c = dot(d, u_eye_g[e].xyz);
        float ci = u_eye_c[e].w, cp = u_eye_g[e].w;
        float t = clamp((c - ci) / (1.0 - ci), 0.0, 1.0);
        vec3 side = normalize(cross(u_eye_g[e].xyz, vec3(0.0, 1.0, 0.0)));
        vec3 up2 = cross(side, u_eye_g[e].xyz);
        float ang = atan(dot(d, up2), dot(d, side));
        float streak = 0.85 + 0.15 * sin(ang * 37.0) * sin(ang * 11.0 + 1.3);
        vec3 iris = u_iris * streak * mix(0.55, 1.15, smoothstep(0.0, 0.35, t));
        float in_iris = smoothstep(ci - 0.004, ci + 0.004, c);
        float in_pupil = smoothstep(cp - 0.0008, cp + 0.0008, c);
        albedo = mix(mix(u_mat[code], iris, in_iris), u_pupil, in_pupil);
    } else if (code == 10) {
        albedo = u_chart_col;
    } else {
        albedo = u_mat[clamp(code, 0, 10)];
    }
    float up = dot(N, u_up);
    vec3 E = mix(u_ground, u_sky, 0.5 + 0.5 * up) * occ.x;
    vec3 S = vec3(0.0);
    float m = max(v_surf.x, 0.03);
    float m2 = m * m;
    for (int i = 0; i < 3; i++) {
        vec3 L = u_light_dir[i];
        float ndl = dot(N, L);
        if (ndl <= 0.0) continue;
        E += u_light_col[i] * ndl * mix(1.0, occ.x, 0.5);
        if (u_spec != 0 && v_surf.y > 0.0) {
            /* Kelemen/Szirmay-Kalos: Beckmann D and Schlick Fresnel (F0 = 0.028,
             * skin's n = 1.4) over the unnormalised half vector's squared length;
             * v_occ.y takes it out of cavities (nostrils, lid margins). */
            vec3 hv = L + V;
            vec3 H = normalize(hv);
            float ndh = max(dot(N, H), 1e-4);
            float c2 = ndh * ndh;
            float D = exp((c2 - 1.0) / (m2 * c2)) / (PI * m2 * c2 * c2);
            float F = 0.028 + 0.972 * pow(clamp(1.0 - dot(H, V), 0.0, 1.0), 5.0);
            S += u_light_col[i] * ndl * max(v_surf.y, 0.0) * occ.y * max(D * F / dot(hv, hv), 0.0);
        }
    }
#ifdef PACKED
    o_g = uvec4(packHalf2x16(E.rg), packHalf2x16(vec2(E.b, occ.y)), unorm10x3(sqrt(clamp(albedo, 0.0, 1.0))),
                r11g11b10(S));
#else
    o_diffuse = vec4(E, -v_p.z);
    o_albedo = vec4(albedo, 1.0);
    o_spec = vec4(S, occ.y);
#endif
}
