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

/* Normals, one transform-feedback pass per head and frame after the
 * blend: recomputed from the blended positions of the triangles around
 * each vertex on the welded surface (area-weighted), so seams and the
 * face/neck boundary stay smooth. Done here once per vertex rather than in
 * rnd__vs_face, which runs for every draw (front and back faces) and for
 * a vertex again in every batch of indices that uses it. */
const char *const rnd__vs_normals =
    "#version 330 core\n"
    "uniform samplerBuffer u_pos;\n"
    "uniform isamplerBuffer u_adj_range;\n"
    "uniform isamplerBuffer u_adj_tris;\n"
    "out vec4 v_nrm;\n"
    "void main() {\n"
    "    int v = gl_VertexID;\n"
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
    "    v_nrm = vec4(len > 0.0 ? n / len : vec3(0.0, 0.0, 1.0), 0.0);\n"
    "}\n";

/* The face: positions from the blended buffer, normals from
 * rnd__vs_normals.
 * The rig's basis sum (Σ wΔb, Σ wΔs, low-frequency at Bw×Bh) comes per
 * vertex as one attribute, computed on the CPU once per state
 * (renderer.c: vertex_basis), and is interpolated: on llvmpipe a second
 * bilinear fetch in every fragment cost 3-7 % of the frame. Plain linear
 * interpolation missed blush-sized detail on the larger triangles (up to
 * ~0.03 of the UV tile); for Σ wΔb each vertex therefore passes its
 * first-order Taylor expansion as f - g·uv/2 and g/2, and the fragment
 * adds (interpolated g/2)·uv: the mean of the linear interpolant and the
 * blended Taylor expansions, whose second-order errors cancel (exact for
 * a quadratic). Σ wΔs, scaled by the small H0, is interpolated plainly.
 * Centroid sampling keeps an MSAA edge pixel from extrapolating them.
 * RIG_MODE 2 fetches the basis per fragment instead (the reference;
 * docs/RENDER.md compares the two); RIG_MODE 0 has no rig (the benchmark's
 * baseline).
 * The eyes and mouth parts live in the same buffers (welded among
 * themselves only), so one blend pass moves skin and parts together. */
const char *const rnd__vs_face =
    "#version 330 core\n"
    "layout(location = 0) in vec2 a_uv;\n"
    "layout(location = 1) in vec4 a_surf;\n" /* roughness, specular scale, material code, fill weight */
    "layout(location = 2) in vec2 a_occ;\n"  /* diffuse occlusion, specular occlusion */
    "layout(location = 3) in vec4 a_bs;\n"   /* the basis sum per vertex (renderer.c: vertex_basis) */
    "uniform samplerBuffer u_pos;\n"
    "uniform samplerBuffer u_nrm;\n" /* rnd__vs_normals' output */
    "uniform samplerBuffer u_rest;\n"
    "uniform mat4 u_model_view;\n"
    "uniform mat4 u_proj;\n"
    "out vec3 v_p;\n"
    "out vec3 v_n;\n"
    "centroid out vec2 v_uv;\n"
    "out vec4 v_surf;\n"
    "out vec2 v_occ;\n"
    "out vec3 v_rest;\n"
    "centroid out vec2 v_bs0;\n"
    "centroid out vec2 v_bsd;\n"
    "void main() {\n"
    "    int v = gl_VertexID;\n"
    "#if RIG_MODE == 1\n"
    "    v_bs0 = a_bs.xy;\n"
    "    v_bsd = a_bs.zw;\n"
    "#else\n"
    "    v_bs0 = vec2(0.0);\n"
    "    v_bsd = vec2(0.0);\n"
    "#endif\n"
    "    vec3 p = texelFetch(u_pos, v).xyz;\n"
    "    vec3 n = texelFetch(u_nrm, v).xyz;\n"
    "    vec4 pv = u_model_view * vec4(p, 1.0);\n"
    "    v_p = pv.xyz;\n"
    "    v_n = mat3(u_model_view) * n;\n"
    "    v_uv = a_uv;\n"
    "    v_surf = a_surf;\n"
    "    v_occ = a_occ;\n"
    "    v_rest = texelFetch(u_rest, v).xyz;\n"
    "    gl_Position = u_proj * pv;\n"
    "}\n";

/* The colour chart: flat patches on a card facing the camera, drawn by the
 * same fragment shader (material code 10: albedo = u_chart_col). */
const char *const rnd__vs_chart =
    "#version 330 core\n"
    "layout(location = 0) in vec3 a_pos;\n"
    "uniform mat4 u_model_view;\n"
    "uniform mat4 u_proj;\n"
    "out vec3 v_p;\n"
    "out vec3 v_n;\n"
    "centroid out vec2 v_uv;\n"
    "out vec4 v_surf;\n"
    "out vec2 v_occ;\n"
    "out vec3 v_rest;\n"
    "centroid out vec2 v_bs0;\n"
    "centroid out vec2 v_bsd;\n"
    "void main() {\n"
    "    v_bs0 = vec2(0.0);\n"
    "    v_bsd = vec2(0.0);\n"
    "    vec4 pv = u_model_view * vec4(a_pos, 1.0);\n"
    "    v_p = pv.xyz;\n"
    "    v_n = mat3(u_model_view) * vec3(0.0, 0.0, 1.0);\n"
    "    v_uv = vec2(0.0);\n"
    "    v_surf = vec4(0.35, 0.0, 10.0, 0.0);\n" /* matte card: no specular */
    "    v_occ = vec2(1.0);\n"
    "    v_rest = a_pos;\n"
    "    gl_Position = u_proj * pv;\n"
    "}\n";

/* The multisampled G buffer in one RGBA32UI target (the compile-time
 * PACKED variant of rnd__fs_face): llvmpipe's multisampled cost grows
 * with the number of colour targets each sample is stored to, so the
 * three are packed into one. Diffuse irradiance and the specular
 * occlusion stay halves as in the RGBA16F targets; albedo (in [0, 1]) is
 * 10 bits per channel after a square root (steps of 0.2 % at 0.3, far
 * below one 8-bit output level); specular is packed like R11G11B10F
 * (rounded halves with 6/6/5 mantissa bits); the view depth comes from
 * the depth buffer in the resolve. */
#define PACK_FNS \
    "uint unorm10x3(vec3 c) {\n" \
    "    uvec3 q = uvec3(round(clamp(c, 0.0, 1.0) * 1023.0));\n" \
    "    return q.r | (q.g << 10) | (q.b << 20);\n" \
    "}\n" \
    "uint r11g11b10(vec3 c) {\n" \
    "    c = clamp(c, 0.0, 65000.0);\n" \
    "    uint r = ((packHalf2x16(vec2(c.r, 0.0)) & 0x7FFFu) + 8u) >> 4;\n" \
    "    uint g = ((packHalf2x16(vec2(c.g, 0.0)) & 0x7FFFu) + 8u) >> 4;\n" \
    "    uint b = ((packHalf2x16(vec2(c.b, 0.0)) & 0x7FFFu) + 16u) >> 5;\n" \
    "    return min(r, 0x7BFu) | (min(g, 0x7BFu) << 11) | (min(b, 0x3DFu) << 22);\n" \
    "}\n"

/* Resolve of the packed G buffer: the same averages over the covered
 * samples as rnd__fs_resolve (covered: a view depth above 0). */
const char *const rnd__fs_resolve_packed =
    "#version 330 core\n"
    "#extension GL_ARB_shading_language_packing : require\n"
    "uniform usampler2DMS u_g;\n"
    "uniform sampler2DMS u_depth;\n"
    "uniform vec2 u_proj_z;\n" /* proj[10], proj[14]: view depth = p14 / (z_ndc + p10) */
    "uniform int u_samples;\n"
    "layout(location = 0) out vec4 o_diffuse;\n"
    "layout(location = 1) out vec4 o_albedo;\n"
    "layout(location = 2) out vec4 o_spec;\n"
    "vec3 unorm10x3(uint u) {\n"
    "    return vec3(float(u & 0x3FFu), float((u >> 10) & 0x3FFu), float((u >> 20) & 0x3FFu)) / 1023.0;\n"
    "}\n"
    "vec3 r11g11b10(uint u) {\n"
    "    return vec3(unpackHalf2x16((u & 0x7FFu) << 4).x, unpackHalf2x16(((u >> 11) & 0x7FFu) << 4).x,\n"
    "                unpackHalf2x16(((u >> 22) & 0x3FFu) << 5).x);\n"
    "}\n"
    "void main() {\n"
    "    ivec2 p = ivec2(gl_FragCoord.xy);\n"
    "    vec4 d = vec4(0.0);\n"
    "    vec3 a = vec3(0.0), s = vec3(0.0);\n"
    "    float n = 0.0, o = 0.0;\n"
    "    for (int i = 0; i < u_samples; i++) {\n"
    "        float z = texelFetch(u_depth, p, i).r;\n"
    "        if (z >= 1.0) continue;\n" /* the clear value: not covered */
    "        uvec4 g = texelFetch(u_g, p, i);\n"
    "        vec2 bo = unpackHalf2x16(g.y);\n"
    "        d += vec4(unpackHalf2x16(g.x), bo.x, u_proj_z.y / (2.0 * z - 1.0 + u_proj_z.x));\n"
    "        o += bo.y;\n"
    "        vec3 ai = unorm10x3(g.z);\n"
    "        a += ai * ai;\n"
    "        s += r11g11b10(g.w);\n"
    "        n += 1.0;\n"
    "    }\n"
    "    if (n == 0.0) { o_diffuse = vec4(0.0); o_albedo = vec4(0.0); o_spec = vec4(0.0); return; }\n"
    "    o_diffuse = d / n;\n"
    "    o_albedo = vec4(a / n, n / float(u_samples));\n"
    "    o_spec = vec4(s / n, o / n);\n"
    "}\n";

/* Steps 2-4 into three render targets: diffuse irradiance (alpha = view
 * depth), albedo (post-scatter texturing: never blurred; alpha = coverage),
 * specular. Material codes (v_surf.z): 0 skin of the back of the head, 1
 * skin with the subject's maps, 2.. the eyes and mouth parts, 10 chart. */
const char *const rnd__fs_face =
    "#version 330 core\n"
    "in vec3 v_p;\n"
    "in vec3 v_n;\n"
    "centroid in vec2 v_uv;\n"
    "in vec4 v_surf;\n"
    "in vec2 v_occ;\n"
    "in vec3 v_rest;\n"
    "centroid in vec2 v_bs0;\n"
    "centroid in vec2 v_bsd;\n"
    "#ifdef PACKED\n"
    "layout(location = 0) out uvec4 o_g;\n"
    PACK_FNS
    "#else\n"
    "layout(location = 0) out vec4 o_diffuse;\n"
    "layout(location = 1) out vec4 o_albedo;\n"
    "layout(location = 2) out vec4 o_spec;\n"
    "#endif\n"
    "uniform sampler2D u_hnh0;\n"  /* RG32F: Hn, H0 */
    "uniform sampler2D u_cm;\n"
    "uniform sampler2D u_basis;\n"
    "uniform sampler2D u_lut;\n"
    "uniform float u_g;\n"
    "uniform vec4 u_back;\n"     /* far back of the head: mean Hn, mean Cm, mean Σ wΔb, mean H0·Σ wΔs */
    "uniform int u_spec;\n"
    "uniform vec3 u_light_dir[3];\n"
    "uniform vec3 u_light_col[3];\n"
    "uniform vec3 u_sky;\n"      /* hemispherical ambient: from above */
    "uniform vec3 u_ground;\n"   /* and from below */
    "uniform vec3 u_up;\n"       /* the head's up axis in view space */
    "uniform vec3 u_mat[11];\n"  /* linear base colour per material code */
    "uniform vec4 u_eye_c[2];\n" /* eye centre (rest, metres), cos(iris half-angle) */
    "uniform vec4 u_eye_g[2];\n" /* gaze axis at rest, cos(pupil half-angle) */
    "uniform vec3 u_iris;\n"
    "uniform vec3 u_pupil;\n"
    "uniform vec3 u_chart_col;\n"
    "const float PI = 3.14159265;\n"
    "float hem(vec2 uv) {\n"
    "    vec2 hh = texture(u_hnh0, uv).rg;\n"
    "#if RIG_MODE == 0\n"          /* Hn as a static texture: the benchmark's baseline */
    "    return hh.x;\n"
    "#else\n"
    "#if RIG_MODE == 2\n"
    "    vec2 bs = texture(u_basis, uv).rg;\n"
    "#else\n"
    "    vec2 bs = vec2(v_bs0.x + dot(v_bsd, uv), v_bs0.y);\n"
    "#endif\n"
    "    return u_g * max(0.0, hh.x + bs.x + hh.y * bs.y);\n"
    "#endif\n"
    "}\n"
    "vec3 skin(float h, float cm) {\n"
    "    vec2 luv = clamp(vec2(pow(max(cm, 0.0) / 0.5, 1.0 / 3.0), pow(max(h, 0.0) / 0.32, 1.0 / 3.0)), 0.0, 1.0);\n"
    "    return texture(u_lut, luv).rgb;\n"
    "}\n"
    "void main() {\n"
    "    vec3 N = normalize(v_n);\n"
    "    vec3 V = normalize(-v_p);\n"
    "    if (dot(N, V) < 0.0) N = -N;\n"
    "    int code = int(v_surf.z + 0.5);\n"
    /* With MSAA a varying is taken at the pixel centre, which may lie
     * outside a partly covered triangle: clamp what must stay in [0, 1]. */
    "    vec2 occ = clamp(v_occ, 0.0, 1.0);\n"
    "    float fill = clamp(v_surf.w, 0.0, 1.0);\n"
    "    vec3 albedo;\n"
    /* llvmpipe runs every side of a branch whose lanes differ, under a
     * mask: the face and the back of the head share one hemoglobin and
     * melanin lookup and one skin() (fill is 0 on the face), rather than
     * each paying for its own. */
    "    if (code <= 1) {\n"
    /* The back of the head continues the face's boundary values (v_uv is
     * the nearest boundary point's face UV) and fades to the state's mean
     * over a few centimetres: no step where the face chart ends. */
    "#if RIG_MODE == 0\n"
    "        float hm = u_back.x;\n"
    "#else\n"
    "        float hm = u_g * max(0.0, u_back.x + u_back.z + u_back.w);\n"
    "#endif\n"
    "        float f = code == 0 ? fill : 0.0;\n"
    "        float h = mix(hem(v_uv), hm, f);\n"
    "        float cm = mix(texture(u_cm, v_uv).r, u_back.y, f);\n"
    "        albedo = skin(h, cm);\n"
    "    } else if (code == 8 || code == 9) {\n"
    /* Sclera, iris and pupil from the angle to the gaze axis at rest, so
     * the pattern turns with the eyeball; edges a little soft, the iris
     * darker at its rim (the limbal ring) and streaked radially. */
    "        int e = code - 8;\n"
    "        vec3 d = normalize(v_rest - u_eye_c[e].xyz);\n"
    "        float c = dot(d, u_eye_g[e].xyz);\n"
    "        float ci = u_eye_c[e].w, cp = u_eye_g[e].w;\n"
    "        float t = clamp((c - ci) / (1.0 - ci), 0.0, 1.0);\n"
    "        vec3 side = normalize(cross(u_eye_g[e].xyz, vec3(0.0, 1.0, 0.0)));\n"
    "        vec3 up2 = cross(side, u_eye_g[e].xyz);\n"
    "        float ang = atan(dot(d, up2), dot(d, side));\n"
    "        float streak = 0.85 + 0.15 * sin(ang * 37.0) * sin(ang * 11.0 + 1.3);\n"
    "        vec3 iris = u_iris * streak * mix(0.55, 1.15, smoothstep(0.0, 0.35, t));\n"
    "        float in_iris = smoothstep(ci - 0.004, ci + 0.004, c);\n"
    "        float in_pupil = smoothstep(cp - 0.0008, cp + 0.0008, c);\n"
    "        albedo = mix(mix(u_mat[code], iris, in_iris), u_pupil, in_pupil);\n"
    "    } else if (code == 10) {\n"
    "        albedo = u_chart_col;\n"
    "    } else {\n"
    "        albedo = u_mat[clamp(code, 0, 10)];\n"
    "    }\n"
    "    float up = dot(N, u_up);\n"
    "    vec3 E = mix(u_ground, u_sky, 0.5 + 0.5 * up) * occ.x;\n"
    "    vec3 S = vec3(0.0);\n"
    "    float m = max(v_surf.x, 0.03);\n"
    "    float m2 = m * m;\n"
    "    for (int i = 0; i < 3; i++) {\n"
    "        vec3 L = u_light_dir[i];\n"
    "        float ndl = dot(N, L);\n"
    "        if (ndl <= 0.0) continue;\n"
    "        E += u_light_col[i] * ndl * mix(1.0, occ.x, 0.5);\n"
    "        if (u_spec != 0 && v_surf.y > 0.0) {\n"
    /* Kelemen/Szirmay-Kalos: Beckmann D and Schlick Fresnel (F0 = 0.028,
     * skin's n = 1.4) over the unnormalised half vector's squared length;
     * v_occ.y takes it out of cavities (nostrils, lid margins). */
    "            vec3 hv = L + V;\n"
    "            vec3 H = normalize(hv);\n"
    "            float ndh = max(dot(N, H), 1e-4);\n"
    "            float c2 = ndh * ndh;\n"
    "            float D = exp((c2 - 1.0) / (m2 * c2)) / (PI * m2 * c2 * c2);\n"
    "            float F = 0.028 + 0.972 * pow(clamp(1.0 - dot(H, V), 0.0, 1.0), 5.0);\n"
    "            S += u_light_col[i] * ndl * max(v_surf.y, 0.0) * occ.y * max(D * F / dot(hv, hv), 0.0);\n"
    "        }\n"
    "    }\n"
    "#ifdef PACKED\n"
    "    o_g = uvec4(packHalf2x16(E.rg), packHalf2x16(vec2(E.b, occ.y)), unorm10x3(sqrt(clamp(albedo, 0.0, 1.0))),\n"
    "                r11g11b10(S));\n"
    "#else\n"
    "    o_diffuse = vec4(E, -v_p.z);\n"
    "    o_albedo = vec4(albedo, 1.0);\n"
    "    o_spec = vec4(S, occ.y);\n"
    "#endif\n"
    "}\n";

/* 4x MSAA resolve of the three targets: each is averaged over the samples
 * the surface covers (alpha of diffuse > 0), so a silhouette pixel keeps
 * the surface's depth for the SSS and its colours, and albedo's alpha
 * carries the coverage the composite blends the background with. */
const char *const rnd__fs_resolve =
    "#version 330 core\n"
    "uniform sampler2DMS u_d;\n"
    "uniform sampler2DMS u_a;\n"
    "uniform sampler2DMS u_s;\n"
    "uniform int u_samples;\n"
    "layout(location = 0) out vec4 o_diffuse;\n"
    "layout(location = 1) out vec4 o_albedo;\n"
    "layout(location = 2) out vec4 o_spec;\n"
    "void main() {\n"
    "    ivec2 p = ivec2(gl_FragCoord.xy);\n"
    "    vec4 d = vec4(0.0), a = vec4(0.0), s = vec4(0.0);\n"
    "    float n = 0.0;\n"
    "    for (int i = 0; i < u_samples; i++) {\n"
    "        vec4 di = texelFetch(u_d, p, i);\n"
    "        if (di.a <= 0.0) continue;\n"
    "        d += di;\n"
    "        a += texelFetch(u_a, p, i);\n"
    "        s += texelFetch(u_s, p, i);\n"
    "        n += 1.0;\n"
    "    }\n"
    "    if (n == 0.0) { o_diffuse = vec4(0.0); o_albedo = vec4(0.0); o_spec = vec4(0.0); return; }\n"
    "    o_diffuse = d / n;\n"
    "    o_albedo = vec4(a.rgb / n, n / float(u_samples));\n"
    "    o_spec = s / n;\n"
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

/* Composite diffuse·albedo + specular, tone map, sRGB encoding, blended
 * over the background by coverage. The default tone map is Khronos PBR
 * Neutral (identity below 0.76 apart from a small black offset, then a
 * hue-keeping highlight roll-off), so base colours reach the display as
 * they are. Its black offset (F90 = 0.04 in the Khronos curve) removes the
 * 4 % Fresnel floor a PBR shader adds everywhere; this renderer's specular
 * adds none away from highlights, so u_f90 is 0 here (with 0.04 lit skin
 * lost 5 L* against its albedo); Hable's filmic curve (white point 11.2) is the alternative.
 * u_show 1 writes the albedo alone (the colour the skin model gives), 2
 * the specular occlusion (white: none). */
const char *const rnd__fs_composite =
    "#version 330 core\n"
    "uniform sampler2D u_diffuse;\n"
    "uniform sampler2D u_albedo;\n"
    "uniform sampler2D u_spec;\n"
    "uniform int u_use_spec;\n"
    "uniform float u_exposure;\n"
    "uniform int u_tonemap;\n" /* 0 neutral, 1 filmic */
    "uniform int u_show;\n"
    "uniform float u_f90;\n"
    "uniform vec3 u_bg;\n"
    "out vec4 o;\n"
    "vec3 hable(vec3 x) {\n"
    "    const float A = 0.15, B = 0.50, C = 0.10, D = 0.20, E = 0.02, F = 0.30;\n"
    "    return ((x * (A * x + C * B) + D * E) / (x * (A * x + B) + D * F)) - E / F;\n"
    "}\n"
    "vec3 neutral(vec3 c) {\n"
    "    float f90 = u_f90, start = 0.8 - f90;\n"
    "    const float desat = 0.15;\n"
    "    float x = min(c.r, min(c.g, c.b));\n"
    "    float off = x < 2.0 * f90 ? x - x * x / (4.0 * max(f90, 1e-6)) : f90;\n"
    "    c -= off;\n"
    "    float peak = max(c.r, max(c.g, c.b));\n"
    "    if (peak < start) return c;\n"
    "    float d = 1.0 - start;\n"
    "    float np = 1.0 - d * d / (peak + d - start);\n"
    "    c *= np / peak;\n"
    "    float g = 1.0 - 1.0 / (desat * (peak - np) + 1.0);\n"
    "    return mix(c, vec3(np), g);\n"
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
    "    vec4 a = texelFetch(u_albedo, p, 0);\n"
    "    if (d.a <= 0.0 || a.a <= 0.0) { o = vec4(u_bg, 1.0); return; }\n"
    "    vec3 t;\n"
    "    if (u_show == 1) {\n"
    "        t = a.rgb;\n"
    "    } else if (u_show == 2) {\n"
    "        t = vec3(texelFetch(u_spec, p, 0).a);\n"
    "    } else {\n"
    "        vec3 c = d.rgb * a.rgb;\n"
    "        if (u_use_spec != 0) c += texelFetch(u_spec, p, 0).rgb;\n"
    "        c *= u_exposure;\n"
    "        t = u_tonemap == 1 ? hable(2.0 * c) / hable(vec3(11.2)) : neutral(c);\n"
    "    }\n"
    "    o = vec4(mix(u_bg, srgb(t), clamp(a.a, 0.0, 1.0)), 1.0);\n"
    "}\n";
