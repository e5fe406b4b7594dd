#include "cli.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <time.h>
#include <unistd.h>

void cli_error(const char *fmt, ...)
{
    va_list ap;
    fputs("blush: ", stderr);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

int cli_usage_error(const char *cmd, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "blush %s: ", cmd);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, " (see blush %s --help)\n", cmd);
    return CLI_USAGE;
}

int cli_has_ext(const char *path, const char *ext)
{
    size_t n = strlen(path), e = strlen(ext);
    return n > e && !strcasecmp(path + n - e, ext);
}

int cli_check_out_ext(const char *cmd, const char *opt, const char *path, const char *ext, const char *what)
{
    if (!path || cli_has_ext(path, ext)) return 0;
    return cli_usage_error(cmd, "%s \"%s\" must end in %s (%s)", opt, path, ext, what);
}

const char *cli_served_name(const char *path, char *buf)
{
    /* blushd's rule (server/subjects.c): the protocol's subject name is the
     * file name less ".exr"; hidden files are no subjects there. */
    const char *b = strrchr(path, '/');
    b = b ? b + 1 : path;
    size_t L = strlen(b);
    if (b[0] == '.' || L <= 4 || L - 4 >= RIG_SUBJECT_NAME_MAX || strcmp(b + L - 4, ".exr")) return NULL;
    memcpy(buf, b, L - 4);
    buf[L - 4] = 0;
    return rig_subject_name_valid(buf) ? buf : NULL;
}

int cli_subject_read(const char *path, rig_subject **out, char *stored, rig_error *err)
{
    if (rig_subject_read(path, out, err) < 0) return -1;
    rig_subject *s = *out;
    snprintf(stored, RIG_SUBJECT_NAME_MAX, "%s", s->name);
    char stem[RIG_SUBJECT_NAME_MAX];
    if (cli_served_name(path, stem)) snprintf(s->name, sizeof s->name, "%s", stem);
    return 0;
}

void cli_print_subject_name(const char *path, const char *stored)
{
    char stem[RIG_SUBJECT_NAME_MAX];
    const char *served = cli_served_name(path, stem);
    printf("subject \"%s\"", served ? served : stored);
    if (served && strcmp(served, stored)) printf(" (stored in the file as \"%s\")", stored);
}

int cli_parse_int(const char *s, long lo, long hi, long *out)
{
    if (!s || !*s) return -1;
    errno = 0;
    char *end;
    long v = strtol(s, &end, 10);
    if (errno || *end || v < lo || v > hi) return -1;
    *out = v;
    return 0;
}

int cli_parse_float(const char *s, double lo, double hi, double *out)
{
    if (!s || !*s) return -1;
    errno = 0;
    char *end;
    double v = strtod(s, &end);
    if (errno || *end || !isfinite(v) || v < lo || v > hi) return -1;
    *out = v;
    return 0;
}

int cli_parse_size(const char *s, int *w, int *h)
{
    if (!s) return -1;
    const char *x = strchr(s, 'x');
    if (!x) return -1;
    char a[32];
    size_t n = (size_t)(x - s);
    if (n == 0 || n >= sizeof a) return -1;
    memcpy(a, s, n);
    a[n] = 0;
    long lw, lh;
    if (cli_parse_int(a, 1, RIG_MAX_SIDE, &lw) < 0 || cli_parse_int(x + 1, 1, RIG_MAX_SIDE, &lh) < 0)
        return -1;
    *w = (int)lw;
    *h = (int)lh;
    return 0;
}

int cli_wants_help(int argc, char **argv)
{
    for (int i = 1; i < argc; i++)
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) return 1;
    return 0;
}

double cli_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

static int progress_off;

void cli_progress_quiet(void) { progress_off = 1; }

/* 0 off, 1 after a second of work, 2 from the start (BLUSH_PROGRESS=always:
 * logs and tests, which should not depend on how fast the machine is). */
static int progress_enabled(void)
{
    if (progress_off) return 0;
    const char *e = getenv("BLUSH_PROGRESS");
    if (e && !strcmp(e, "always")) return 2;
    if (e) return atoi(e) != 0;
    return isatty(2);
}

void cli_progress_begin(cli_progress *p, const char *what)
{
    p->what = what;
    p->t0 = p->last = cli_now();
    p->shown = 0;
    p->f0 = 0;
    p->f1 = 1;
    p->done = 0;
    p->pct = -1;
}

void cli_progress_update(cli_progress *p, double fraction)
{
    if (!(fraction >= 0)) fraction = 0;
    if (fraction > 1) fraction = 1;
    double f = p->f0 + (p->f1 - p->f0) * fraction;
    if (f > p->done) p->done = f;
    int on = progress_enabled();
    if (!on) return;
    double t = cli_now();
    int pct = (int)(p->done * 100.0 + 1e-9);
    if (on == 2) {
        /* Every whole percent, whatever the time. */
        if (pct == p->pct) return;
    } else if (t - p->t0 < 1.0 || (p->shown && t - p->last < 0.25)) {
        /* Only after a second of work, at most a few times a second. */
        return;
    }
    p->last = t;
    p->shown = 1;
    p->pct = pct;
    fprintf(stderr, "\rblush: %s %3d%% (%.1f s)", p->what, pct, t - p->t0);
    fflush(stderr);
}

void cli_progress_span(cli_progress *p, double f0, double f1)
{
    p->f0 = f0;
    p->f1 = f1;
    cli_progress_update(p, 0);
}

void cli_progress_cb(void *ctx, double fraction) { cli_progress_update((cli_progress *)ctx, fraction); }

void cli_progress_end(cli_progress *p)
{
    if (p->shown) fprintf(stderr, "\rblush: %s done (%.1f s)    \n", p->what, cli_now() - p->t0);
}

static rig_pool *the_pool;

static void destroy_pool(void)
{
    rig_pool_destroy(the_pool);
    the_pool = NULL;
}

rig_pool *cli_pool(void)
{
    if (!the_pool) {
        const char *e = getenv("BLUSH_THREADS");
        int n = e ? atoi(e) : 0;
        rig_error err;
        if (rig_pool_create(n, &the_pool, &err) < 0) return NULL; /* NULL: run serially */
        atexit(destroy_pool);
    }
    return the_pool;
}

