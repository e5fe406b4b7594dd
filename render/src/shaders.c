/* GLSL 3.30 core sources, embedded so the binary is self-contained.
 * Each says in its comment which step of MODEL.md section 6 it is. */
#include "rnd_internal.h"

/* Step 1: blend shapes, one transform-feedback pass per RND_SHAPES_PER_PASS
 * active shapes. Input positions are the base pose (first pass) or the
 * previous pass's output; deltas are dense per shape in a buffer texture
 * (shape s, vertex v at s*u_nverts + v). Only the active shapes are listed,
 * so zero weights cost nothing. */
const char *const rnd__vs_blend =
    "#version 330 core\n"
    "uniform samplerBuffer u_src;\n"
    "uniform samplerBuffer u_deltas;\n"
    "uniform int u_nverts;\n"
    "uniform int u_count;\n"
    "uniform int u_shape[64];\n"
    "uniform float u_weight[64];\n"
    "out vec4 v_pos;\n"
    "void main() {\n"
    "    int v = gl_VertexID;\n"
    "    vec3 p = texelFetch(u_src, v).xyz;\n"
    "    for (int i = 0; i < u_count; i++)\n"
    "        p += u_weight[i] * texelFetch(u_deltas, u_shape[i] * u_nverts + v).xyz;\n"
    "    v_pos = vec4(p, 1.0);\n"
    "}\n";

/* The face: positions from the blended buffer, normals recomputed from the
 * blended positions of the triangles around each vertex on the welded
 * surface (area-weighted), so seams and the face/neck boundary stay smooth. */
const char *const rnd__vs_face =
    "#version 330 core\n"
    "layout(location = 0) in vec2 a_uv;\n"
    "layout(location = 1) in vec4 a_surf;\n" /* roughness, specular scale, face map flag */
    "uniform samplerBuffer u_pos;\n"
    "uniform isamplerBuffer u_adj_range;\n"
    "uniform isamplerBuffer u_adj_tris;\n"
    "uniform mat4 u_model_view;\n"
    "uniform mat4 u_proj;\n"
    "out vec3 v_p;\n"
    "out vec3 v_n;\n"
    "out vec2 v_uv;\n"
    "out vec4 v_surf;\n"
    "void main() {\n"
    "    int v = gl_VertexID;\n"
    "    vec3 p = texelFetch(u_pos, v).xyz;\n"
    "    ivec2 r = texelFetch(u_adj_range, v).xy;\n"
    "    vec3 n = vec3(0.0);\n"
    "    for (int j = 0; j < r.y; j++) {\n"
    "        ivec4 t = texelFetch(u_adj_tris, r.x + j);\n"
    "        vec3 a = texelFetch(u_pos, t.x).xyz;\n"
    "        vec3 b = texelFetch(u_pos, t.y).xyz;\n"
    "        vec3 c = texelFetch(u_pos, t.z).xyz;\n"
    "        n += cross(b - a, c - a);\n"
    "    }\n"
    "    float len = length(n);\n"
    "    n = len > 0.0 ? n / len : vec3(0.0, 0.0, 1.0);\n"
    "    vec4 pv = u_model_view * vec4(p, 1.0);\n"
    "    v_p = pv.xyz;\n"
    "    v_n = mat3(u_model_view) * n;\n"
    "    v_uv = a_uv;\n"
    "    v_surf = a_surf;\n"
    "    gl_Position = u_proj * pv;\n"
    "}\n";

/* Steps 2-4 into three render targets: diffuse irradiance (alpha = view
 * depth), albedo (post-scatter texturing: never blurred), specular. */
const char *const rnd__fs_face =
    "#version 330 core\n"
    "in vec3 v_p;\n"
    "in vec3 v_n;\n"
    "in vec2 v_uv;\n"
    "in vec4 v_surf;\n"
    "layout(location = 0) out vec4 o_diffuse;\n"
    "layout(location = 1) out vec4 o_albedo;\n"
    "layout(location = 2) out vec4 o_spec;\n"
    "uniform sampler2D u_hn;\n"
    "uniform sampler2D u_h0;\n"
    "uniform sampler2D u_cm;\n"
    "uniform sampler2D u_basis;\n" /* RG32F at Bw×Bh: Σ wΔb, Σ wΔs */
    "uniform sampler2D u_lut;\n"
    "uniform int u_rig;\n"       /* 0: Hn as a static texture (benchmark baseline) */
    "uniform float u_g;\n"
    "uniform vec2 u_back;\n"     /* back of the head: mean Hn, mean Cm */
    "uniform int u_spec;\n"
    "uniform vec3 u_light_dir[3];\n"
    "uniform vec3 u_light_col[3];\n"
    "uniform vec3 u_ambient;\n"
    "const float PI = 3.14159265;\n"
    "void main() {\n"
    "    vec3 N = normalize(v_n);\n"
    "    vec3 V = normalize(-v_p);\n"
    "    if (dot(N, V) < 0.0) N = -N;\n"
    "    float h, cm;\n"
    "    if (v_surf.z > 0.5) {\n"
    "        float hn = texture(u_hn, v_uv).r;\n"
    "        cm = texture(u_cm, v_uv).r;\n"
    "        if (u_rig != 0) {\n"
    "            vec2 bs = texture(u_basis, v_uv).rg;\n"
    "            h = u_g * max(0.0, hn + bs.x + texture(u_h0, v_uv).r * bs.y);\n"
    "        } else {\n"
    "            h = hn;\n"
    "        }\n"
    "    } else {\n"
    "        h = (u_rig != 0 ? u_g : 1.0) * u_back.x;\n"
    "        cm = u_back.y;\n"
    "    }\n"
    "    vec2 luv = clamp(vec2(pow(max(cm, 0.0) / 0.5, 1.0 / 3.0), pow(max(h, 0.0) / 0.32, 1.0 / 3.0)), 0.0, 1.0);\n"
    "    vec3 albedo = texture(u_lut, luv).rgb;\n"
    "    vec3 E = u_ambient;\n"
    "    vec3 S = vec3(0.0);\n"
    "    float m = max(v_surf.x, 0.05);\n"
    "    float m2 = m * m;\n"
    "    for (int i = 0; i < 3; i++) {\n"
    "        vec3 L = u_light_dir[i];\n"
    "        float ndl = dot(N, L);\n"
    "        if (ndl <= 0.0) continue;\n"
    "        E += u_light_col[i] * ndl;\n"
    "        if (u_spec != 0) {\n"
    /* Kelemen/Szirmay-Kalos: Beckmann D and Schlick Fresnel (F0 = 0.028,
     * skin's n = 1.4) over the unnormalised half vector's squared length. */
    "            vec3 hv = L + V;\n"
    "            vec3 H = normalize(hv);\n"
    "            float ndh = max(dot(N, H), 1e-4);\n"
    "            float c2 = ndh * ndh;\n"
    "            float D = exp((c2 - 1.0) / (m2 * c2)) / (PI * m2 * c2 * c2);\n"
    "            float F = 0.028 + 0.972 * pow(1.0 - max(dot(H, V), 0.0), 5.0);\n"
    "            S += u_light_col[i] * ndl * v_surf.y * max(D * F / dot(hv, hv), 0.0);\n"
    "        }\n"
    "    }\n"
    "    o_diffuse = vec4(E, -v_p.z);\n"
    "    o_albedo = vec4(albedo, 1.0);\n"
    "    o_spec = vec4(S, 1.0);\n"
    "}\n";

/* A full-screen triangle without attributes (core profile still needs a
 * bound VAO). */
const char *const rnd__vs_quad =
    "#version 330 core\n"
    "void main() {\n"
    "    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));\n"
    "    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);\n"
    "}\n";

/* UV-space mode: one fragment per map texel (x, y) = row y of the map, so
 * the readback lines up with rig_eval's output. Hn, H0, Cm are fetched
 * exactly; the basis is upsampled with explicit bilinear weights at
 * u = (x + 0.5)·Bw/W − 0.5 (MODEL.md section 3) in full float precision,
 * because hardware filtering keeps only 8 fractional bits of the weight. */
const char *const rnd__fs_uv =
    "#version 330 core\n"
    "uniform sampler2D u_hn;\n"
    "uniform sampler2D u_h0;\n"
    "uniform sampler2D u_cm;\n"
    "uniform sampler2D u_basis;\n"
    "uniform sampler2D u_lut;\n"
    "uniform ivec2 u_size;\n"
    "uniform ivec2 u_bsize;\n"
    "uniform int u_rig;\n"
    "uniform float u_g;\n"
    "uniform int u_content;\n"
    "uniform int u_y0;\n" /* first map row of this band */
    "out vec4 o;\n"
    "vec2 basis_at(ivec2 p) {\n"
    "    vec2 uv = (vec2(p) + 0.5) * vec2(u_bsize) / vec2(u_size) - 0.5;\n"
    "    vec2 f0 = floor(uv);\n"
    "    vec2 fr = uv - f0;\n"
    "    ivec2 lo = clamp(ivec2(f0), ivec2(0), u_bsize - 1);\n"
    "    ivec2 hi = clamp(ivec2(f0) + 1, ivec2(0), u_bsize - 1);\n"
    "    vec2 a = texelFetch(u_basis, ivec2(lo.x, lo.y), 0).rg;\n"
    "    vec2 b = texelFetch(u_basis, ivec2(hi.x, lo.y), 0).rg;\n"
    "    vec2 c = texelFetch(u_basis, ivec2(lo.x, hi.y), 0).rg;\n"
    "    vec2 d = texelFetch(u_basis, ivec2(hi.x, hi.y), 0).rg;\n"
    "    vec2 top = a + (b - a) * fr.x;\n"
    "    vec2 bot = c + (d - c) * fr.x;\n"
    "    return top + (bot - top) * fr.y;\n"
    "}\n"
    "void main() {\n"
    "    ivec2 p = ivec2(gl_FragCoord.xy) + ivec2(0, u_y0);\n"
    "    float hn = texelFetch(u_hn, p, 0).r;\n"
    "    float h = hn;\n"
    "    if (u_rig != 0) {\n"
    "        vec2 bs = basis_at(p);\n"
    "        h = u_g * max(0.0, hn + bs.x + texelFetch(u_h0, p, 0).r * bs.y);\n"
    "    }\n"
    "    if (u_content == 1) { o = vec4(h, 0.0, 0.0, 1.0); return; }\n"
    "    float cm = texelFetch(u_cm, p, 0).r;\n"
    "    vec2 luv = clamp(vec2(pow(max(cm, 0.0) / 0.5, 1.0 / 3.0), pow(max(h, 0.0) / 0.32, 1.0 / 3.0)), 0.0, 1.0);\n"
    "    o = vec4(texture(u_lut, luv).rgb, 1.0);\n"
    "}\n";

/* Screen-space separable SSS (after Jimenez et al. 2009/2015), one 1-D
 * pass per direction over the diffuse irradiance only. The kernel is the
 * sum-of-Gaussians skin profile (d'Eon et al. 2007), normalised per
 * channel so it moves light without tinting it (colourless skin, the
 * paper's choice: the colour comes from the albedo after scattering).
 * Offsets are millimetres on the skin, turned into pixels by the depth:
 * px = mm · 1e-3 · focal / depth. Samples that jump in depth (another
 * surface, the background) fall back to the centre value. */
const char *const rnd__fs_sss =
    "#version 330 core\n"
    "uniform sampler2D u_src;\n"
    "uniform vec2 u_dir;\n"
    "uniform vec2 u_size;\n"
    "uniform float u_focal;\n"
    "uniform float u_width;\n"
    "uniform int u_n;\n"
    "uniform vec4 u_kernel[33];\n" /* rgb weight, offset in mm */
    "out vec4 o;\n"
    "void main() {\n"
    "    vec4 c = texelFetch(u_src, ivec2(gl_FragCoord.xy), 0);\n"
    "    if (c.a <= 0.0) { o = c; return; }\n"
    "    float px_per_mm = u_width * 1e-3 * u_focal / c.a;\n"
    "    vec3 acc = c.rgb * u_kernel[0].rgb;\n"
    "    for (int i = 1; i < u_n; i++) {\n"
    "        vec2 at = (gl_FragCoord.xy + u_dir * (u_kernel[i].a * px_per_mm)) / u_size;\n"
    "        vec4 s = texture(u_src, at);\n"
    "        float t = s.a <= 0.0 ? 1.0 : clamp(abs(s.a - c.a) / 0.005, 0.0, 1.0);\n"
    "        acc += mix(s.rgb, c.rgb, t) * u_kernel[i].rgb;\n"
    "    }\n"
    "    o = vec4(acc, c.a);\n"
    "}\n";

/* Composite diffuse·albedo + specular, filmic tone map (Hable's curve,
 * white point 11.2), sRGB encoding; the background gets its exact colour. */
const char *const rnd__fs_composite =
    "#version 330 core\n"
    "uniform sampler2D u_diffuse;\n"
    "uniform sampler2D u_albedo;\n"
    "uniform sampler2D u_spec;\n"
    "uniform int u_use_spec;\n"
    "uniform float u_exposure;\n"
    "uniform vec3 u_bg;\n"
    "out vec4 o;\n"
    "vec3 hable(vec3 x) {\n"
    "    const float A = 0.15, B = 0.50, C = 0.10, D = 0.20, E = 0.02, F = 0.30;\n"
    "    return ((x * (A * x + C * B) + D * E) / (x * (A * x + B) + D * F)) - E / F;\n"
    "}\n"
    "vec3 srgb(vec3 c) {\n"
    "    c = clamp(c, 0.0, 1.0);\n"
    "    vec3 lo = c * 12.92;\n"
    "    vec3 hi = 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055;\n"
    "    return mix(hi, lo, vec3(lessThanEqual(c, vec3(0.0031308))));\n"
    "}\n"
    "void main() {\n"
    "    ivec2 p = ivec2(gl_FragCoord.xy);\n"
    "    vec4 d = texelFetch(u_diffuse, p, 0);\n"
    "    if (d.a <= 0.0) { o = vec4(u_bg, 1.0); return; }\n"
    "    vec3 c = d.rgb * texelFetch(u_albedo, p, 0).rgb;\n"
    "    if (u_use_spec != 0) c += texelFetch(u_spec, p, 0).rgb;\n"
    "    c *= u_exposure;\n"
    "    vec3 t = hable(2.0 * c) / hable(vec3(11.2));\n"
    "    o = vec4(srgb(t), 1.0);\n"
    "}\n";
