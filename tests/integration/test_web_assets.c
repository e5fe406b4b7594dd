/* blushd's render assets on --http (docs/WEB.md "Assets") as a black box:
 * 401 without a valid Bearer token, 404 outside the served set, the
 * manifest's URLs carrying the SHA-1 of their bytes, cache headers and
 * 304, the shader files byte for byte as the renderer embeds them, the
 * containers' framing, the subject's f16 maps against the subject file,
 * a replaced subject (file rewritten, SIGHUP) getting a new URL, and the
 * assets made off the loop: a 503 with Retry-After while they are made,
 * /healthz answered while a large subject's asset is being made. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "rig.h"
#include "rnd.h"
#include "test.h"
#include "wire.h"

#define VIEW_TOKEN "view-token-1"

typedef struct server {
    test_blushd d;
    pid_t pid; /* d.pid, for the SIGHUP case */
    int http, metrics;
    int ports[2];
    char subj[700];
} server;

static void make_subject_sized(const char *dir, const char *name, float level, int size)
{
    rig_error err;
    rig_map neutral, t1;
    ASSERT_OK(rig_map_alloc(&neutral, size, size, &err));
    ASSERT_OK(rig_map_alloc(&t1, size, size, &err));
    for (int i = 0; i < size * size; i++) {
        neutral.data[i] = level + 0.02f * (float)(i % 7) / 7.0f;
        t1.data[i] = neutral.data[i] + 0.05f * (float)((i / size) % 5) / 5.0f;
    }
    rig_target tg[1] = { { "anger", &t1 } };
    rig_build_params p = { 0 };
    p.name = name;
    p.basis_width = size / 2;
    p.basis_height = size / 2;
    rig_subject *s = NULL;
    if (rig_subject_build(&neutral, NULL, tg, 1, &p, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "build: %s", err.msg);
    char path[800];
    snprintf(path, sizeof path, "%s/%s.exr", dir, name);
    if (rig_subject_write(path, s, &err) < 0) test_fail_at(__FILE__, __LINE__, "write: %s", err.msg);
    rig_subject_free(s);
    rig_map_free(&neutral);
    rig_map_free(&t1);
}

static void make_subject(const char *dir, float level) { make_subject_sized(dir, "ann", level, 32); }

static void start(server *sv, int big)
{
    memset(sv, 0, sizeof *sv);
    const char *t = test_tmpdir();
    char tokens[700], hpf[700], mpf[700];
    snprintf(sv->subj, sizeof sv->subj, "%s/subjects", t);
    mkdir(sv->subj, 0755);
    make_subject(sv->subj, 0.05f);
    if (big) make_subject_sized(sv->subj, "big", 0.05f, big);
    snprintf(tokens, sizeof tokens, "%s/tokens", t);
    FILE *f = fopen(tokens, "w");
    ASSERT(f);
    fputs("viewer " VIEW_TOKEN " actor\n", f);
    fclose(f);
    snprintf(hpf, sizeof hpf, "%s/http-port", t);
    snprintf(mpf, sizeof mpf, "%s/metrics-port", t);
    const char *args[] = { "--subjects", sv->subj, "--tokens", tokens, "--listen", "127.0.0.1:0", "--http",
                           "127.0.0.1:0", "--http-port-file", hpf, "--metrics", "127.0.0.1:0",
                           "--metrics-port-file", mpf, "--threads", "1", NULL };
    const char *more[] = { hpf, mpf, NULL };
    test_blushd_start(&sv->d, &(test_blushd_spec){ .args = args, .more_port_files = more, .more_ports = sv->ports });
    sv->http = sv->ports[0];
    sv->metrics = sv->ports[1];
    sv->pid = sv->d.pid;
}

static void stop(server *sv)
{
    int st = test_blushd_stop(&sv->d, SIGTERM, 10000);
    if (st != 0) test_fail_at(__FILE__, __LINE__, "blushd exit %d (log %s)", st, sv->d.log);
}

/* One request; the whole response into a malloc'd buffer (NUL after it). */
static char *http(int port, const char *req, size_t *len)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    ASSERT(fd >= 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ASSERT(connect(fd, (struct sockaddr *)&a, sizeof a) == 0);
    size_t rl = strlen(req);
    ASSERT(send(fd, req, rl, MSG_NOSIGNAL) == (ssize_t)rl);
    size_t cap = 1 << 16, n = 0;
    char *out = malloc(cap);
    ASSERT(out);
    for (;;) {
        struct pollfd pf = { fd, POLLIN, 0 };
        if (poll(&pf, 1, 10000) <= 0) test_fail_at(__FILE__, __LINE__, "no HTTP response to %.60s", req);
        if (n + 65536 + 1 > cap) {
            cap *= 2;
            out = realloc(out, cap);
            ASSERT(out);
        }
        ssize_t k = recv(fd, out + n, cap - 1 - n, 0);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) break;
        n += (size_t)k;
    }
    out[n] = 0;
    close(fd);
    if (len) *len = n;
    return out;
}

static char *get(int port, const char *path, const char *token, size_t *len)
{
    char req[1024];
    snprintf(req, sizeof req, "GET %s HTTP/1.1\r\nHost: x\r\n%s%s%s\r\n", path, token ? "Authorization: Bearer " : "",
             token ? token : "", token ? "\r\n" : "");
    return http(port, req, len);
}

static const char *body_of(const char *r) { const char *b = strstr(r, "\r\n\r\n"); ASSERT(b); return b + 4; }

/* The manifest once it is there: the assets are made by jobs, and until
 * then the answer is a 503 with Retry-After (asked again every 20 ms, as
 * long as a sanitizer may need; counted in *waits). */
static char *manifest(int port, const char *subject, int *waits)
{
    char path[256];
    snprintf(path, sizeof path, "/assets/manifest.json?subject=%s", subject);
    for (int i = 0; i < 3000; i++) {
        char *r = get(port, path, VIEW_TOKEN, NULL);
        if (strncmp(r, "HTTP/1.1 503 ", 13)) return r;
        ASSERT_STR_CONTAINS(r, "Retry-After: 1\r\n");
        ASSERT_STR_CONTAINS(r, "being prepared");
        free(r);
        if (waits) (*waits)++;
        usleep(20000);
    }
    test_fail_at(__FILE__, __LINE__, "the manifest of %s stayed 503 for 60 s", subject);
    return NULL;
}

/* The URL of a manifest entry ("name":{"url":"..."), copied into out. */
static void url_of(const char *manifest, const char *name, char *out, size_t cap)
{
    char key[128];
    snprintf(key, sizeof key, "\"%s\":{\"url\":\"", name);
    const char *p = strstr(manifest, key);
    if (!p) test_fail_at(__FILE__, __LINE__, "manifest has no %s: %.300s", name, manifest);
    p += strlen(key);
    const char *e = strchr(p, '"');
    ASSERT(e && (size_t)(e - p) < cap);
    memcpy(out, p, (size_t)(e - p));
    out[e - p] = 0;
}

/* The URL's hash must be the first 16 hex digits of its body's SHA-1. */
static void check_hash(const char *url, const char *body, size_t n)
{
    uint8_t dg[20];
    ws_sha1(body, n, dg);
    char hx[17];
    for (int i = 0; i < 8; i++) snprintf(hx + 2 * i, 3, "%02x", dg[i]);
    ASSERT(strncmp(url, "/assets/", 8) == 0);
    if (memcmp(url + 8, hx, 16) != 0) test_fail_at(__FILE__, __LINE__, "%s: body hash %s", url, hx);
}

static float half_to_float(uint16_t h)
{
    int e = (h >> 10) & 31, m = h & 1023;
    float v = e == 0 ? ldexpf((float)m, -24) : e == 31 ? INFINITY : ldexpf((float)(m | 1024), e - 25);
    return (h & 0x8000) ? -v : v;
}

/* Offset of array name in a BLSA container (its header checked). */
static size_t array_at(const char *b, size_t n, const char *name, size_t *count)
{
    ASSERT(n > 12 && !memcmp(b, "BLSA", 4));
    uint32_t v, hl;
    memcpy(&v, b + 4, 4);
    memcpy(&hl, b + 8, 4);
    ASSERT_EQ_INT(v, 1);
    ASSERT(12 + (size_t)hl <= n);
    char *h = strndup(b + 12, hl);
    ASSERT(h);
    const char *bytes = strstr(h, "\"bytes\":");
    ASSERT(bytes);
    ASSERT_EQ_INT(strtoull(bytes + 8, NULL, 10), n);
    char key[96];
    snprintf(key, sizeof key, "\"%s\":{\"type\":", name);
    const char *p = strstr(h, key);
    if (!p) test_fail_at(__FILE__, __LINE__, "no array %s", name);
    const char *o = strstr(p, "\"offset\":"), *c = strstr(p, "\"count\":");
    ASSERT(o && c);
    size_t off = strtoull(o + 9, NULL, 10);
    *count = strtoull(c + 8, NULL, 10);
    free(h);
    ASSERT(off % 4 == 0 && off < n);
    return off;
}

static void test_assets(void)
{
    server sv;
    start(&sv, 0);
    size_t n;
    /* Tokens: none, a wrong one, a wrong scheme: 401 naming the scheme. */
    char *r = get(sv.http, "/assets/manifest.json?subject=ann", NULL, NULL);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 401 Unauthorized\r\n");
    ASSERT_STR_CONTAINS(r, "WWW-Authenticate: Bearer");
    free(r);
    r = get(sv.http, "/assets/manifest.json?subject=ann", "not-a-token", NULL);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 401 ");
    free(r);
    r = http(sv.http, "GET /assets/manifest.json HTTP/1.1\r\nHost: x\r\nAuthorization: Basic " VIEW_TOKEN "\r\n\r\n",
             NULL);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 401 ");
    free(r);
    /* The manifest. */
    char *m = manifest(sv.http, "ann", NULL);
    ASSERT_STR_CONTAINS(m, "HTTP/1.1 200 OK\r\n");
    ASSERT_STR_CONTAINS(m, "Cache-Control: no-store\r\n");
    ASSERT_STR_CONTAINS(m, "\"name\":\"ann\"");
    r = get(sv.http, "/assets/manifest.json?subject=nobody", VIEW_TOKEN, NULL);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 404 ");
    free(r);
    /* Every shader file byte for byte, with its hash and cache headers. */
    for (int i = 0; i < rnd_shader_nfiles; i++) {
        char url[256];
        url_of(m, rnd_shader_files[i].name, url, sizeof url);
        r = get(sv.http, url, VIEW_TOKEN, &n);
        ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
        ASSERT_STR_CONTAINS(r, "Cache-Control: private, max-age=31536000, immutable\r\n");
        const char *b = body_of(r);
        size_t bl = n - (size_t)(b - r);
        ASSERT_EQ_INT(bl, rnd_shader_files[i].len);
        ASSERT(!memcmp(b, rnd_shader_files[i].src, bl));
        check_hash(url, b, bl);
        free(r);
    }
    /* face.bin: its framing, and a conditional GET. */
    char furl[256];
    url_of(m, "face.bin", furl, sizeof furl);
    r = get(sv.http, furl, VIEW_TOKEN, &n);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    const char *b = body_of(r);
    size_t bl = n - (size_t)(b - r), cnt;
    check_hash(furl, b, bl);
    size_t at = array_at(b, bl, "attr", &cnt);
    ASSERT(cnt > 8 * 20000 && at + cnt * 4 <= bl);
    ASSERT_STR_CONTAINS(b + 12, "\"nshapes\":55");
    ASSERT_STR_CONTAINS(b + 12, "\"expressions\":{");
    ASSERT_STR_CONTAINS(b + 12, "\"arkit\":[");
    free(r);
    char shurl[256];
    url_of(m, "shapes.bin", shurl, sizeof shurl);
    r = get(sv.http, shurl, VIEW_TOKEN, &n);
    b = body_of(r);
    bl = n - (size_t)(b - r);
    check_hash(shurl, b, bl);
    at = array_at(b, bl, "delta_start", &cnt);
    ASSERT_EQ_INT(cnt, 56);
    free(r);
    char req[512];
    snprintf(req, sizeof req, "GET %s HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer %s\r\nIf-None-Match: \"%.16s\"\r\n\r\n",
             furl, VIEW_TOKEN, furl + 8);
    r = http(sv.http, req, &n);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 304 Not Modified\r\n");
    ASSERT(n == (size_t)(body_of(r) - r)); /* no body */
    free(r);
    /* lut.bin */
    char lurl[256];
    url_of(m, "lut.bin", lurl, sizeof lurl);
    r = get(sv.http, lurl, VIEW_TOKEN, &n);
    b = body_of(r);
    bl = n - (size_t)(b - r);
    check_hash(lurl, b, bl);
    at = array_at(b, bl, "rgb", &cnt);
    ASSERT(cnt >= 3 * 16 * 16);
    free(r);
    /* The subject: Hn as f16 against the file. */
    char surl[256];
    {
        const char *p = strstr(m, "\"subject\":{\"name\":\"ann\",\"url\":\"");
        ASSERT(p);
        p += strlen("\"subject\":{\"name\":\"ann\",\"url\":\"");
        const char *e = strchr(p, '"');
        memcpy(surl, p, (size_t)(e - p));
        surl[e - p] = 0;
    }
    r = get(sv.http, surl, VIEW_TOKEN, &n);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    b = body_of(r);
    bl = n - (size_t)(b - r);
    check_hash(surl, b, bl);
    ASSERT_STR_CONTAINS(b + 12, "\"bases\":[\"anger\"]");
    at = array_at(b, bl, "hn", &cnt);
    ASSERT_EQ_INT(cnt, 32 * 32);
    char path[800];
    snprintf(path, sizeof path, "%s/ann.exr", sv.subj);
    rig_subject *s = NULL;
    rig_error err;
    ASSERT_OK(rig_subject_read(path, &s, &err));
    for (size_t i = 0; i < cnt; i++) {
        uint16_t h;
        memcpy(&h, b + at + 2 * i, 2);
        ASSERT_NEAR(half_to_float(h), s->neutral[i], 1e-3 * fabsf(s->neutral[i]) + 1e-7);
    }
    at = array_at(b, bl, "db_anger", &cnt);
    ASSERT_EQ_INT(cnt, 16 * 16);
    rig_subject_free(s);
    free(r);
    /* Outside the served set: 404 (with a token), 401 first without one. */
    static const char *bad[] = { "/assets/0000000000000000/face.bin", "/assets/", "/assets/../index.html",
                                 "/assets/manifest.json/x" };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        r = get(sv.http, bad[i], VIEW_TOKEN, NULL);
        ASSERT_STR_CONTAINS(r, "HTTP/1.1 404 ");
        free(r);
        r = get(sv.http, bad[i], NULL, NULL);
        ASSERT_STR_CONTAINS(r, "HTTP/1.1 401 ");
        free(r);
    }
    /* A replaced subject gets a new URL (the file rewritten, SIGHUP). */
    make_subject(sv.subj, 0.07f);
    kill(sv.pid, SIGHUP);
    char surl2[256] = "";
    for (int i = 0; i < 500; i++) {
        usleep(20000);
        char *m2 = manifest(sv.http, "ann", NULL);
        const char *p = strstr(m2, "\"url\":\"");
        ASSERT(p);
        p += 7;
        snprintf(surl2, sizeof surl2, "%.*s", (int)(strchr(p, '"') - p), p);
        free(m2);
        if (strcmp(surl2, surl)) break;
    }
    if (!strcmp(surl2, surl)) test_fail_at(__FILE__, __LINE__, "subject URL unchanged after replace: %s", surl);
    r = get(sv.http, surl2, VIEW_TOKEN, &n);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    b = body_of(r);
    check_hash(surl2, b, n - (size_t)(b - r));
    free(r);
    free(m);
    stop(&sv);
}

/* The assets are made off the loop. Right after start the static set is
 * still being made (~0.8 s in Release): the manifest is a 503 with
 * Retry-After while /healthz answers. Then a 2048² subject, whose f16
 * asset takes a job a while (40 MB converted and hashed): its first
 * manifest is a 503 (a job was queued, nothing made on the loop), and
 * /healthz is answered while the manifest still says 503; then its asset
 * is served, hashed and framed as the small one's. */
static void test_off_the_loop(void)
{
    server sv;
    start(&sv, 2048);
    int waits = 0;
    double t0 = test_now_ms();
    char *r = get(sv.http, "/assets/manifest.json", VIEW_TOKEN, NULL);
    int early = !strncmp(r, "HTTP/1.1 503 ", 13);
    if (early) {
        ASSERT_STR_CONTAINS(r, "Retry-After: 1\r\n");
        char *h = get(sv.metrics, "/healthz", NULL, NULL);
        ASSERT_STR_CONTAINS(h, "HTTP/1.1 200 ");
        free(h);
    }
    free(r);
    r = manifest(sv.http, "ann", &waits);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    free(r);
    printf("static set ready %.0f ms after the port file (%d answers 503 before; first ask %s)\n",
           test_now_ms() - t0, waits, early ? "503" : "200");
    /* The large subject. */
    r = get(sv.http, "/assets/manifest.json?subject=big", VIEW_TOKEN, NULL);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 503 ");
    ASSERT_STR_CONTAINS(r, "Retry-After: 1\r\n");
    ASSERT_STR_CONTAINS(r, "subject big's render asset is being prepared");
    free(r);
    int healthz_during = 0, polls = 0;
    double worst = 0;
    for (;;) {
        double a = test_now_ms();
        char *h = get(sv.metrics, "/healthz", NULL, NULL);
        double took = test_now_ms() - a;
        ASSERT_STR_CONTAINS(h, "HTTP/1.1 200 ");
        free(h);
        r = get(sv.http, "/assets/manifest.json?subject=big", VIEW_TOKEN, NULL);
        polls++;
        if (strncmp(r, "HTTP/1.1 503 ", 13)) break;
        healthz_during++;
        if (took > worst) worst = took;
        free(r);
        if (polls > 6000) test_fail_at(__FILE__, __LINE__, "big's asset not made in 60 s");
        usleep(10000);
    }
    printf("big's asset: /healthz answered %d times while it was being made (slowest %.1f ms)\n", healthz_during,
           worst);
    ASSERT(healthz_during >= 1);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    const char *p = strstr(r, "\"subject\":{\"name\":\"big\",\"url\":\"");
    ASSERT(p);
    p += strlen("\"subject\":{\"name\":\"big\",\"url\":\"");
    char surl[256];
    snprintf(surl, sizeof surl, "%.*s", (int)(strchr(p, '"') - p), p);
    free(r);
    size_t n;
    r = get(sv.http, surl, VIEW_TOKEN, &n);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    const char *b = body_of(r);
    size_t bl = n - (size_t)(b - r), cnt;
    check_hash(surl, b, bl);
    size_t at = array_at(b, bl, "hn", &cnt);
    ASSERT_EQ_INT(cnt, 2048 * 2048);
    at = array_at(b, bl, "ds_anger", &cnt);
    ASSERT_EQ_INT(cnt, 1024 * 1024);
    ASSERT(at + 2 * cnt <= bl);
    free(r);
    /* Cached: the next manifest names it at once, with the same URL. */
    r = get(sv.http, "/assets/manifest.json?subject=big", VIEW_TOKEN, NULL);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    ASSERT_STR_CONTAINS(r, surl);
    free(r);
    stop(&sv);
}

static const test_case cases[] = {
    TEST(test_assets),
    TEST(test_off_the_loop),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
