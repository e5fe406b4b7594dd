/* Small GL helpers: programs, textures, framebuffers, error checks. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

static GLuint compile(const char *name, GLenum type, const char *src, char *err, size_t errlen)
{
    GLuint sh = glCreateShader(type);
    glShaderSource(sh, 1, &src, NULL);
    glCompileShader(sh);
    GLint ok = 0;
    glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetShaderInfoLog(sh, sizeof log, NULL, log);
        rnd__err(err, errlen, RIG_EINTERNAL, "GL: %s %s shader does not compile: %s", name,
                 type == GL_VERTEX_SHADER ? "vertex" : "fragment", log);
        glDeleteShader(sh);
        return 0;
    }
    return sh;
}

GLuint rnd__program(const char *name, const char *vs, const char *fs, const char *const *tf_varyings,
                    int ntf, char *err, size_t errlen)
{
    GLuint v = compile(name, GL_VERTEX_SHADER, vs, err, errlen);
    if (!v) return 0;
    GLuint f = 0;
    if (fs) {
        f = compile(name, GL_FRAGMENT_SHADER, fs, err, errlen);
        if (!f) {
            glDeleteShader(v);
            return 0;
        }
    }
    GLuint p = glCreateProgram();
    glAttachShader(p, v);
    if (f) glAttachShader(p, f);
    if (ntf > 0) glTransformFeedbackVaryings(p, ntf, (const GLchar *const *)tf_varyings, GL_INTERLEAVED_ATTRIBS);
    glLinkProgram(p);
    glDeleteShader(v);
    if (f) glDeleteShader(f);
    GLint ok = 0;
    glGetProgramiv(p, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetProgramInfoLog(p, sizeof log, NULL, log);
        rnd__err(err, errlen, RIG_EINTERNAL, "GL: %s program does not link: %s", name, log);
        glDeleteProgram(p);
        return 0;
    }
    return p;
}

GLuint rnd__texture(GLenum ifmt, int w, int h, GLenum filter)
{
    GLuint t = 0;
    glGenTextures(1, &t);
    glBindTexture(GL_TEXTURE_2D, t);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, (GLint)filter);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, (GLint)filter);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAX_LEVEL, 0);
    GLenum fmt = GL_RGBA, type = GL_FLOAT;
    switch (ifmt) {
    case GL_R32F: fmt = GL_RED; break;
    case GL_RG32F: fmt = GL_RG; break;
    case GL_RGB32F: fmt = GL_RGB; break;
    case GL_RGBA8: type = GL_UNSIGNED_BYTE; break;
    case GL_DEPTH_COMPONENT32F: fmt = GL_DEPTH_COMPONENT; break;
    case GL_DEPTH_COMPONENT24: fmt = GL_DEPTH_COMPONENT; type = GL_UNSIGNED_INT; break;
    default: break;
    }
    glTexImage2D(GL_TEXTURE_2D, 0, (GLint)ifmt, w, h, 0, fmt, type, NULL);
    return t;
}

GLuint rnd__fbo(const GLuint *colors, int n, GLuint depth, char *err, size_t errlen)
{
    GLuint f = 0;
    glGenFramebuffers(1, &f);
    glBindFramebuffer(GL_FRAMEBUFFER, f);
    GLenum bufs[8];
    for (int i = 0; i < n && i < 8; i++) {
        glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + i, GL_TEXTURE_2D, colors[i], 0);
        bufs[i] = GL_COLOR_ATTACHMENT0 + i;
    }
    if (depth) glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, depth, 0);
    glDrawBuffers(n, bufs);
    GLenum st = glCheckFramebufferStatus(GL_FRAMEBUFFER);
    if (st != GL_FRAMEBUFFER_COMPLETE) {
        rnd__err(err, errlen, RIG_EUNSUPPORTED, "GL: framebuffer incomplete (0x%x)", (unsigned)st);
        glDeleteFramebuffers(1, &f);
        return 0;
    }
    return f;
}

int rnd__gl_check(const char *where, char *err, size_t errlen)
{
    GLenum first = glGetError();
    if (first == GL_NO_ERROR) return 0;
    /* Drain the rest so the next check starts clean. */
    for (int i = 0; i < 32 && glGetError() != GL_NO_ERROR; i++) {
    }
    const char *name = "GL error";
    switch (first) {
    case GL_INVALID_ENUM: name = "GL_INVALID_ENUM"; break;
    case GL_INVALID_VALUE: name = "GL_INVALID_VALUE"; break;
    case GL_INVALID_OPERATION: name = "GL_INVALID_OPERATION"; break;
    case GL_INVALID_FRAMEBUFFER_OPERATION: name = "GL_INVALID_FRAMEBUFFER_OPERATION"; break;
    case GL_OUT_OF_MEMORY: name = "GL_OUT_OF_MEMORY"; break;
    default: break;
    }
    return rnd__err(err, errlen, first == GL_OUT_OF_MEMORY ? RIG_ENOMEM : RIG_EINTERNAL,
                    "GL: %s in %s", name, where);
}

void rnd__bind_tex(GLuint prog, const char *name, int unit, GLenum target, GLuint tex)
{
    glActiveTexture(GL_TEXTURE0 + unit);
    glBindTexture(target, tex);
    glUniform1i(glGetUniformLocation(prog, name), unit);
}
