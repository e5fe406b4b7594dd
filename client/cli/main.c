/* blush-client — the thin client: global options, command dispatch, and the
 * helpers every command shares. */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>

#include "bcli.h"
#include "wire.h"

bcli_global bcli_opts = { .host = "127.0.0.1", .port = 7421, .token = NULL };

typedef struct bcli_command {
    const char *name;
    int (*main)(int argc, char **argv);
    const char *summary;
} bcli_command;

static const bcli_command commands[] = {
    { "subjects", bcli_subjects_main, "list the server's subjects and their bases" },
    { "set", bcli_set_main, "set the state of a (shared) rig once" },
    { "watch", bcli_watch_main, "subscribe to a rig's frames, save them, print latency" },
    { "play", bcli_play_main, "drive a rig with a CSV timeline at its own pace" },
    { "record", bcli_record_main, "record what a rig applies as a Live Link Face CSV take" },
    { "upload", bcli_upload_main, "upload a neutral map: a new subject by appearance transfer" },
    { "livelink", bcli_livelink_main, "replay Live Link Face packets over UDP; latency bench" },
    { "loadtest", bcli_loadtest_main, "many concurrent operators and viewers; JSON report" },
    { NULL, NULL, NULL },
};

static void usage(FILE *f)
{
    fprintf(f,
            "usage: blush-client [--connect HOST:PORT | --connect unix:PATH] [--token T | --token-file FILE]\n"
            "                    COMMAND ...\n"
            "       (blush-client COMMAND --help for details)\n\n"
            "options:\n"
            "  --connect HOST:PORT  server address (default 127.0.0.1:7421)\n"
            "  --token T            token for HELLO (default \"blush\"; any token is an\n"
            "                       operator on a server without --tokens). A token on\n"
            "                       the command line shows in ps: prefer one of these:\n"
            "  --token-file FILE    the token is the file's first line\n"
            "  (environment)        BLUSH_TOKEN=T, used when neither option is given\n"
            "  --help, --version\n\ncommands:\n");
    for (const bcli_command *c = commands; c->name; c++) fprintf(f, "  %-10s %s\n", c->name, c->summary);
}

void bcli_error(const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "blush-client: ");
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

int bcli_usage_error(const char *cmd, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "blush-client %s: ", cmd);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, " (try blush-client %s --help)\n", cmd);
    return BCLI_USAGE;
}

int bcli_wants_help(int argc, char **argv)
{
    for (int i = 1; i < argc; i++)
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) return 1;
    return 0;
}

int bcli_parse_int(const char *s, long lo, long hi, long *out)
{
    if (!s || !*s) return -1;
    char *end = NULL;
    long v = strtol(s, &end, 10);
    if (*end || v < lo || v > hi) return -1;
    *out = v;
    return 0;
}

int bcli_parse_double(const char *s, double lo, double hi, double *out)
{
    if (!s || !*s) return -1;
    char *end = NULL;
    double v = strtod(s, &end);
    if (*end || !isfinite(v) || v < lo || v > hi) return -1;
    *out = v;
    return 0;
}

int bcli_parse_size(const char *s, int *w, int *h)
{
    const char *x = s ? strchr(s, 'x') : NULL;
    if (!x) return -1;
    char a[16];
    size_t n = (size_t)(x - s);
    if (n == 0 || n >= sizeof a) return -1;
    memcpy(a, s, n);
    a[n] = 0;
    long lw, lh;
    if (bcli_parse_int(a, 1, 65535, &lw) < 0 || bcli_parse_int(x + 1, 1, 65535, &lh) < 0) return -1;
    *w = (int)lw;
    *h = (int)lh;
    return 0;
}

static int name_ok(const char *s)
{
    size_t n = strlen(s);
    if (n < 1 || n > 63) return 0;
    for (size_t i = 0; i < n; i++) {
        char c = s[i];
        if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
              c == '-'))
            return 0;
    }
    return 1;
}

int bcli_parse_target(const char *s, char *subject, char *instance)
{
    subject[0] = instance[0] = 0;
    const char *slash = strchr(s, '/');
    size_t n = slash ? (size_t)(slash - s) : strlen(s);
    if (n < 1 || n >= BLUSH_CLIENT_SUBJECT_MAX) return -1;
    memcpy(subject, s, n);
    subject[n] = 0;
    if (!name_ok(subject)) return -1;
    if (slash) {
        size_t m = strlen(slash + 1);
        if (m < 1 || m >= BLUSH_CLIENT_SUBJECT_MAX) return -1;
        memcpy(instance, slash + 1, m + 1);
        if (!name_ok(instance)) return -1;
    }
    return 0;
}

void bcli_config(blush_client_config *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->host = bcli_opts.host;
    cfg->port = bcli_opts.port;
    cfg->token = bcli_opts.token;
    cfg->token_hint = "--token, BLUSH_TOKEN or --token-file";
    cfg->name = "blush-client";
}

static void on_signal(uv_signal_t *h, int signum)
{
    (void)signum;
    bcli_signals *s = h->data;
    s->count++;
    if (s->fn) s->fn(s->user);
}

void bcli_signals_start(uv_loop_t *loop, bcli_signals *s, void (*fn)(void *), void *user)
{
    memset(s, 0, sizeof *s);
    s->fn = fn;
    s->user = user;
    uv_signal_init(loop, &s->sigint);
    uv_signal_init(loop, &s->sigterm);
    s->sigint.data = s->sigterm.data = s;
    uv_signal_start(&s->sigint, on_signal, SIGINT);
    uv_signal_start(&s->sigterm, on_signal, SIGTERM);
}

void bcli_signals_stop(bcli_signals *s)
{
    uv_close((uv_handle_t *)&s->sigint, NULL);
    uv_close((uv_handle_t *)&s->sigterm, NULL);
}

void bcli_drain(uv_loop_t *loop)
{
    uv_run(loop, UV_RUN_DEFAULT);
}

double bcli_now_s(void) { return (double)blush_client_now() / 1e9; }

static int parse_connect(const char *s)
{
    if (!strncmp(s, "unix:", 5)) {
        if (strlen(s) >= sizeof bcli_opts.host || !s[5]) return -1;
        snprintf(bcli_opts.host, sizeof bcli_opts.host, "%s", s);
        return 0;
    }
    /* HOST:PORT, [V6]:PORT */
    const char *colon = strrchr(s, ':');
    if (!colon) return -1;
    long port;
    if (bcli_parse_int(colon + 1, 1, 65535, &port) < 0) return -1;
    const char *h = s;
    size_t n = (size_t)(colon - s);
    if (n >= 2 && h[0] == '[' && h[n - 1] == ']') {
        h++;
        n -= 2;
    }
    if (n == 0 || n >= sizeof bcli_opts.host) return -1;
    memcpy(bcli_opts.host, h, n);
    bcli_opts.host[n] = 0;
    bcli_opts.port = (int)port;
    return 0;
}

/* --token-file: the first line, without its line end. The file is read
 * whole (a token file is tiny; more than 4 KiB is a wrong path). */
static char token_buf[WIRE_TOKEN_MAX + 1];
static int read_token_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        bcli_error("--token-file %s: %s", path, strerror(errno));
        return -1;
    }
    char buf[4097];
    size_t n = fread(buf, 1, sizeof buf, f);
    int bad = ferror(f);
    fclose(f);
    if (bad) {
        bcli_error("--token-file %s: read error", path);
        return -1;
    }
    if (n == sizeof buf) {
        bcli_error("--token-file %s: over 4096 bytes; a token file holds one line", path);
        return -1;
    }
    size_t len = 0;
    while (len < n && buf[len] != '\n' && buf[len] != '\r') len++;
    for (size_t k = 0; k < len; k++)
        if ((unsigned char)buf[k] < 0x20 || buf[k] == 0x7f) {
            bcli_error("--token-file %s: the first line has a control byte at %zu", path, k + 1);
            return -1;
        }
    if (len == 0) {
        bcli_error("--token-file %s: the first line is empty", path);
        return -1;
    }
    if (len > WIRE_TOKEN_MAX) {
        bcli_error("--token-file %s: the token is %zu bytes, over %d", path, len, WIRE_TOKEN_MAX);
        return -1;
    }
    memcpy(token_buf, buf, len);
    token_buf[len] = 0;
    bcli_opts.token = token_buf;
    return 0;
}

int main(int argc, char **argv)
{
    int i = 1;
    const char *token_file = NULL;
    while (i < argc && argv[i][0] == '-') {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            usage(stdout);
            return BCLI_OK;
        }
        if (!strcmp(argv[i], "--version")) {
            printf("blush-client %s\n", BLUSH_VERSION);
            return BCLI_OK;
        }
        if (!strcmp(argv[i], "--connect") && i + 1 < argc) {
            if (parse_connect(argv[i + 1]) < 0) {
                bcli_error("--connect \"%s\" is not HOST:PORT or unix:PATH", argv[i + 1]);
                return BCLI_USAGE;
            }
            i += 2;
            continue;
        }
        if (!strcmp(argv[i], "--token") && i + 1 < argc) {
            bcli_opts.token = argv[i + 1];
            i += 2;
            continue;
        }
        if (!strcmp(argv[i], "--token-file") && i + 1 < argc) {
            token_file = argv[i + 1];
            i += 2;
            continue;
        }
        bcli_error("unknown option \"%s\" (try blush-client --help)", argv[i]);
        return BCLI_USAGE;
    }
    /* --token, then --token-file, then $BLUSH_TOKEN; none: the library's
     * default, and a server that wants a token says so. */
    if (bcli_opts.token && token_file) {
        bcli_error("--token and --token-file both given: choose one");
        return BCLI_USAGE;
    }
    if (!bcli_opts.token && token_file && read_token_file(token_file) < 0) return BCLI_USAGE;
    if (!bcli_opts.token) {
        const char *env = getenv("BLUSH_TOKEN");
        if (env && *env) bcli_opts.token = env;
    }
    if (i >= argc) {
        usage(stderr);
        return BCLI_USAGE;
    }
    for (const bcli_command *c = commands; c->name; c++)
        if (!strcmp(argv[i], c->name)) return c->main(argc - i, argv + i);
    bcli_error("unknown command \"%s\" (try blush-client --help)", argv[i]);
    return BCLI_USAGE;
}
