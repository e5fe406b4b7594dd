/* The GL 3.3 core host of the shader files (the .glsl files of render/shaders/, embedded
 * by cmake/BlushEmbedShaders.cmake as rnd_shader_files): the prelude this
 * host puts before each file, and the lookup by name. The web viewer puts
 * its own GLSL ES 3.00 prelude before the same files (client/web/gl_render.js). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

const rnd_shader_file *rnd_shader_find(const char *name)
{
    if (!name) return NULL;
    for (int i = 0; i < rnd_shader_nfiles; i++)
        if (!strcmp(rnd_shader_files[i].name, name)) return &rnd_shader_files[i];
    return NULL;
}

/* The per-vertex buffers are buffer textures in GL: one texel per vertex
 * (or per entry), fetched by index. */
static const char PRELUDE[] = "#version 330 core\n"
                              "%s"
                              "#define BUF_F samplerBuffer\n"
                              "#define BUF_I isamplerBuffer\n"
                              "#define BUF_FETCH(s, i) texelFetch(s, i)\n"
                              "%s"
                              "#line 1\n";

char *rnd__shader_source(const char *file, const char *extension, const char *defines, char *err, size_t errlen)
{
    const rnd_shader_file *f = rnd_shader_find(file);
    if (!f) {
        rnd__err(err, errlen, RIG_EINTERNAL, "shader %s: not among the embedded files", file);
        return NULL;
    }
    const char *ext = extension ? extension : "", *def = defines ? defines : "";
    int n = snprintf(NULL, 0, PRELUDE, ext, def);
    if (n < 0) {
        rnd__err(err, errlen, RIG_EINTERNAL, "shader %s: prelude does not format", file);
        return NULL;
    }
    char *s = malloc((size_t)n + f->len + 1);
    if (!s) {
        rnd__err(err, errlen, RIG_ENOMEM, "shader %s: out of memory", file);
        return NULL;
    }
    snprintf(s, (size_t)n + 1, PRELUDE, ext, def);
    memcpy(s + n, f->src, f->len + 1);
    return s;
}

GLuint rnd__program_files(const char *name, const char *vs_file, const char *fs_file, const char *extension,
                          const char *defines, const char *const *tf_varyings, int ntf, char *err, size_t errlen)
{
    char *vs = rnd__shader_source(vs_file, extension, defines, err, errlen);
    if (!vs) return 0;
    char *fs = NULL;
    if (fs_file) {
        fs = rnd__shader_source(fs_file, extension, defines, err, errlen);
        if (!fs) {
            free(vs);
            return 0;
        }
    }
    GLuint p = rnd__program(name, vs, fs, tf_varyings, ntf, err, errlen);
    free(vs);
    free(fs);
    return p;
}
