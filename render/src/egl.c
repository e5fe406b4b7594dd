/* EGL with no window system: display selection and the one context.
 *
 * Order (STYLE.md "Threads"): the EGL device platform when a GPU driver
 * offers a hardware device (NVIDIA's EGL, Mesa on a DRM device), Mesa's
 * surfaceless platform otherwise (llvmpipe on a CPU-only machine), then the
 * default display. Extensions are matched by exact token. */
#include <dlfcn.h>
#include <link.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "rnd_internal.h"

int rnd__err(char *err, size_t errlen, int code, const char *fmt, ...)
{
    if (err && errlen) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, errlen, fmt, ap);
        va_end(ap);
    }
    return code;
}

int rnd__has_token(const char *list, const char *token)
{
    if (!list || !token || !*token) return 0;
    size_t n = strlen(token);
    const char *p = list;
    while (*p) {
        while (*p == ' ') p++;
        const char *q = p;
        while (*q && *q != ' ') q++;
        if ((size_t)(q - p) == n && !memcmp(p, token, n)) return 1;
        p = q;
    }
    return 0;
}

static const char *egl_errstr(EGLint e)
{
    switch (e) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    default: return "EGL error";
    }
}

/* A display of the device platform: the index-th device when index >= 0,
 * else the first hardware (non-software) device. */
static EGLDisplay device_display(int index, int want_hw, char *what, size_t whatlen)
{
    const char *cext = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
    if (!rnd__has_token(cext, "EGL_EXT_platform_device")) return EGL_NO_DISPLAY;
    if (!rnd__has_token(cext, "EGL_EXT_device_enumeration") &&
        !rnd__has_token(cext, "EGL_EXT_device_base"))
        return EGL_NO_DISPLAY;
    PFNEGLQUERYDEVICESEXTPROC query_devices =
        (PFNEGLQUERYDEVICESEXTPROC)eglGetProcAddress("eglQueryDevicesEXT");
    PFNEGLQUERYDEVICESTRINGEXTPROC query_string =
        (PFNEGLQUERYDEVICESTRINGEXTPROC)eglGetProcAddress("eglQueryDeviceStringEXT");
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_display =
        (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    if (!query_devices || !get_display) return EGL_NO_DISPLAY;
    /* Sixteen devices is more than any machine this runs on has GPUs. */
    EGLDeviceEXT devs[16];
    EGLint n = 0;
    if (!query_devices(16, devs, &n) || n <= 0) return EGL_NO_DISPLAY;
    for (EGLint i = 0; i < n; i++) {
        if (index >= 0 && i != index) continue;
        const char *dext = query_string ? query_string(devs[i], EGL_EXTENSIONS) : NULL;
        int software = rnd__has_token(dext, "EGL_MESA_device_software");
        if (want_hw && software) continue;
        EGLDisplay d = get_display(EGL_PLATFORM_DEVICE_EXT, devs[i], NULL);
        if (d == EGL_NO_DISPLAY) continue;
        snprintf(what, whatlen, "device %d of %d%s", (int)i, (int)n, software ? ", software" : "");
        return d;
    }
    return EGL_NO_DISPLAY;
}

static EGLDisplay surfaceless_display(void)
{
    const char *cext = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
    if (!rnd__has_token(cext, "EGL_MESA_platform_surfaceless")) return EGL_NO_DISPLAY;
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_display =
        (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    if (!get_display) return EGL_NO_DISPLAY;
    return get_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
}

/* Mesa frees all but 112 bytes at eglTerminate and then unloads its driver,
 * so LeakSanitizer reports the rest from "<unknown module>" and no
 * suppression can name it (measured on Mesa 22.3). Pinning the loaded
 * driver modules (RTLD_NODELETE on what is already mapped) keeps them
 * named at exit, where tests/lsan.supp matches them; in a normal run it
 * only skips an unload that process exit makes moot. */
static int pin_driver_module(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size; (void)data;
    const char *n = info->dlpi_name;
    if (n && *n && (strstr(n, "_dri.so") || strstr(n, "EGL_mesa") || strstr(n, "gallium") || strstr(n, "glapi")))
        dlopen(n, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    return 0;
}

/* Tries to initialise d; on failure terminates it. */
static int try_init(EGLDisplay d)
{
    if (d == EGL_NO_DISPLAY) return 0;
    EGLint major = 0, minor = 0;
    if (eglInitialize(d, &major, &minor)) {
        dl_iterate_phdr(pin_driver_module, NULL);
        return 1;
    }
    return 0;
}

static int make_context(rnd__egl *e, char *err, size_t errlen)
{
    if (!eglBindAPI(EGL_OPENGL_API))
        return rnd__err(err, errlen, RIG_EUNSUPPORTED, "EGL (%s): eglBindAPI(OpenGL) failed: %s",
                        e->platform, egl_errstr(eglGetError()));
    const char *dext = eglQueryString(e->dpy, EGL_EXTENSIONS);
    if (!rnd__has_token(dext, "EGL_KHR_surfaceless_context"))
        return rnd__err(err, errlen, RIG_EUNSUPPORTED,
                        "EGL (%s): no EGL_KHR_surfaceless_context, cannot render without a surface",
                        e->platform);
    EGLConfig cfg = (EGLConfig)0;
    EGLint ncfg = 0;
    const EGLint cattr[] = { EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE };
    if (!eglChooseConfig(e->dpy, cattr, &cfg, 1, &ncfg) || ncfg < 1) {
        if (!rnd__has_token(dext, "EGL_KHR_no_config_context"))
            return rnd__err(err, errlen, RIG_EUNSUPPORTED, "EGL (%s): no OpenGL config", e->platform);
        cfg = (EGLConfig)0; /* EGL_NO_CONFIG_KHR */
    }
    /* 4.6 is refused by Mesa's llvmpipe; 3.3 is the baseline the shaders need. */
    static const int versions[][2] = { { 4, 5 }, { 4, 3 }, { 3, 3 } };
    for (size_t i = 0; i < sizeof versions / sizeof versions[0]; i++) {
        const EGLint attr[] = { EGL_CONTEXT_MAJOR_VERSION, versions[i][0],
                                EGL_CONTEXT_MINOR_VERSION, versions[i][1],
                                EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                                EGL_NONE };
        e->ctx = eglCreateContext(e->dpy, cfg, EGL_NO_CONTEXT, attr);
        if (e->ctx != EGL_NO_CONTEXT) {
            e->gl_major = versions[i][0];
            e->gl_minor = versions[i][1];
            break;
        }
    }
    if (e->ctx == EGL_NO_CONTEXT)
        return rnd__err(err, errlen, RIG_EUNSUPPORTED,
                        "EGL (%s): no OpenGL 3.3+ core context: %s", e->platform,
                        egl_errstr(eglGetError()));
    if (!eglMakeCurrent(e->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, e->ctx))
        return rnd__err(err, errlen, RIG_EUNSUPPORTED, "EGL (%s): eglMakeCurrent failed: %s",
                        e->platform, egl_errstr(eglGetError()));
    const char *ren = (const char *)glGetString(GL_RENDERER);
    const char *ver = (const char *)glGetString(GL_VERSION);
    snprintf(e->gl_renderer, sizeof e->gl_renderer, "%s", ren ? ren : "?");
    snprintf(e->gl_version, sizeof e->gl_version, "%s", ver ? ver : "?");
    return 0;
}

int rnd__egl_open(rnd__egl *e, rnd_platform platform, int device_index, char *err, size_t errlen)
{
    memset(e, 0, sizeof *e);
    e->dpy = EGL_NO_DISPLAY;
    e->ctx = EGL_NO_CONTEXT;
    char what[64] = "";
    if (platform == RND_PLATFORM_AUTO || platform == RND_PLATFORM_DEVICE) {
        int idx = platform == RND_PLATFORM_DEVICE ? device_index : -1;
        EGLDisplay d = device_display(idx, platform == RND_PLATFORM_AUTO, what, sizeof what);
        if (try_init(d)) {
            e->dpy = d;
            snprintf(e->platform, sizeof e->platform, "device");
        } else if (platform == RND_PLATFORM_DEVICE) {
            return rnd__err(err, errlen, RIG_EUNSUPPORTED,
                            "EGL: no usable device %d on the device platform (EGL_EXT_platform_device)",
                            device_index);
        }
    }
    if (e->dpy == EGL_NO_DISPLAY &&
        (platform == RND_PLATFORM_AUTO || platform == RND_PLATFORM_SURFACELESS)) {
        EGLDisplay d = surfaceless_display();
        if (try_init(d)) {
            e->dpy = d;
            snprintf(e->platform, sizeof e->platform, "surfaceless");
        } else if (platform == RND_PLATFORM_SURFACELESS) {
            return rnd__err(err, errlen, RIG_EUNSUPPORTED,
                            "EGL: the surfaceless platform (EGL_MESA_platform_surfaceless) is not available");
        }
    }
    if (e->dpy == EGL_NO_DISPLAY &&
        (platform == RND_PLATFORM_AUTO || platform == RND_PLATFORM_DEFAULT)) {
        EGLDisplay d = eglGetDisplay(EGL_DEFAULT_DISPLAY);
        if (try_init(d)) {
            e->dpy = d;
            snprintf(e->platform, sizeof e->platform, "default");
        }
    }
    if (e->dpy == EGL_NO_DISPLAY)
        return rnd__err(err, errlen, RIG_EUNSUPPORTED,
                        "EGL: no display (tried the device, surfaceless and default platforms; "
                        "install libegl-mesa0 and libgl1-mesa-dri for llvmpipe)");
    int rc = make_context(e, err, errlen);
    if (rc < 0) {
        rnd__egl_close(e);
        return rc;
    }
    if (*what) {
        size_t l = strlen(e->platform);
        snprintf(e->platform + l, sizeof e->platform - l, " (%s)", what);
    }
    return 0;
}

void rnd__egl_close(rnd__egl *e)
{
    if (e->dpy != EGL_NO_DISPLAY) {
        eglMakeCurrent(e->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
        if (e->ctx != EGL_NO_CONTEXT) eglDestroyContext(e->dpy, e->ctx);
        eglTerminate(e->dpy);
        eglReleaseThread();
    }
    e->dpy = EGL_NO_DISPLAY;
    e->ctx = EGL_NO_CONTEXT;
}
