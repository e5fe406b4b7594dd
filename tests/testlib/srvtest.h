/* srvtest.h — blushd as a black box for test programs: synthetic subjects,
 * starting and stopping the server process, a blocking v1 client that
 * speaks the wire (cl_*, hello/login, do_open, send_state, subscribe), the
 * expectations a case is made of (EXPECT_REPLY/EXPECT_ERROR, their _TO
 * forms that send and expect in one line, pre_welcome/expect_answer for
 * raw bytes, expect_closed), the frame wait (EXPECT_FRAME, DROP_FRAME),
 * hand-written bytes (put16 ... frame_msg), RSS, logs and /metrics, and
 * blushd run to its exit (EXPECT_BLUSHD_EXIT, expect_tokens_refused) for
 * start-up refusals. Shared
 * by the server tests in tests/integration/ and by tests/hostile/, so that
 * each case reads as its case alone; every helper is static (each program
 * uses a subset), so unused ones are not warnings. */
#ifndef BLUSH_SRVTEST_H
#define BLUSH_SRVTEST_H

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "rig.h"
#include "test.h"
#include "wire.h"

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"

/* ------------------------------------------------------------------ */
/* Subjects                                                            */

static void fill_map(rig_map *m, int w, int h, float base, float amp, int seed)
{
    rig_error err;
    ASSERT_OK(rig_map_alloc(m, w, h, &err));
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float v = base + amp * (0.5f + 0.5f * sinf(0.37f * (float)(x + seed) + 0.23f * (float)(y * (seed + 1))));
            m->data[y * w + x] = v;
        }
}

/* ann: 32x24 with melanin, bases anger and fear; bo: 16x16, no melanin. */
static void make_subject(const char *dir, const char *name, int w, int h, int melanin)
{
    rig_error err;
    rig_map neutral, mel, t1, t2;
    fill_map(&neutral, w, h, 0.05f, 0.05f, 1);
    fill_map(&mel, w, h, 0.05f, 0.1f, 2);
    fill_map(&t1, w, h, 0.10f, 0.08f, 3);
    fill_map(&t2, w, h, 0.03f, 0.02f, 4);
    rig_target tg[2] = { { "anger", &t1 }, { "fear", &t2 } };
    rig_build_params p = { 0 };
    p.name = name;
    p.basis_width = w / 2;
    p.basis_height = h / 2;
    rig_subject *s = NULL;
    if (rig_subject_build(&neutral, melanin ? &mel : NULL, tg, melanin ? 2 : 1, &p, NULL, &s, &err) < 0)
        test_fail_at(__FILE__, __LINE__, "build: %s", err.msg);
    char path[1024];
    snprintf(path, sizeof path, "%s/%s.exr", dir, name);
    if (rig_subject_write(path, s, &err) < 0) test_fail_at(__FILE__, __LINE__, "write: %s", err.msg);
    rig_subject_free(s);
    rig_map_free(&neutral);
    rig_map_free(&mel);
    rig_map_free(&t1);
    rig_map_free(&t2);
}

static char subjects_dir[600];
/* When set, writes the program's own subjects into the folder instead of
 * ann and bo. */
static void (*srvtest_subjects)(const char *dir);

static void make_subjects(void)
{
    snprintf(subjects_dir, sizeof subjects_dir, "%s/subjects", test_tmpdir());
    mkdir(subjects_dir, 0755);
    if (srvtest_subjects) {
        srvtest_subjects(subjects_dir);
        return;
    }
    make_subject(subjects_dir, "ann", 32, 24, 1);
    make_subject(subjects_dir, "bo", 16, 16, 0);
}

/* ------------------------------------------------------------------ */
/* The server process                                                  */

typedef struct server {
    pid_t pid;
    int port, mport, hport, uport;
    char log[700];
} server;

/* When non-zero, the server's soft RLIMIT_NOFILE (descriptor exhaustion
 * cases run the server with few descriptors rather than open thousands). */
static int srvtest_nofile;
/* When set, the server also serves --http (hport) from a small web root. */
static int srvtest_http;
/* When set, the server also receives Live Link Face on an ephemeral UDP
 * port (uport) and applies it to this "subject/instance" rig. */
static const char *srvtest_livelink_rig;

/* The child's setup before exec (test_blushd_spec.in_child). */
static void srvtest_in_child(void *user)
{
    (void)user;
    char cache[700];
    snprintf(cache, sizeof cache, "%s/cache", test_tmpdir());
    setenv("BLUSH_CACHE_DIR", cache, 1);
    if (srvtest_nofile > 0) {
        struct rlimit rl;
        getrlimit(RLIMIT_NOFILE, &rl);
        rl.rlim_cur = (rlim_t)srvtest_nofile;
        setrlimit(RLIMIT_NOFILE, &rl);
    }
}

static void start_server_args(server *sv, const char *const *extra, int metrics)
{
    if (!subjects_dir[0]) make_subjects();
    char portfile[700];
    snprintf(portfile, sizeof portfile, "%s/port", test_tmpdir());
    /* Port 0 and a port file for every listener: a port picked here and
     * handed over could be taken by the server's own --listen 127.0.0.1:0
     * before --metrics binds it (seen as "address already in use" under
     * parallel load). */
    const char *more[4];
    int *more_at[4], nmore = 0;
    const char *argv[64];
    int n = 0;
    argv[n++] = "--subjects"; argv[n++] = subjects_dir;
    argv[n++] = "--listen"; argv[n++] = "127.0.0.1:0";
    argv[n++] = "--threads"; argv[n++] = "2";
    char mpf[700];
    sv->mport = 0;
    if (metrics) {
        snprintf(mpf, sizeof mpf, "%s/metrics-port", test_tmpdir());
        argv[n++] = "--metrics"; argv[n++] = "127.0.0.1:0";
        argv[n++] = "--metrics-port-file"; argv[n++] = mpf;
        more[nmore] = mpf; more_at[nmore++] = &sv->mport;
    }
    char hpf[700], web[700];
    sv->hport = 0;
    if (srvtest_http) {
        snprintf(hpf, sizeof hpf, "%s/http-port", test_tmpdir());
        snprintf(web, sizeof web, "%s/web", test_tmpdir());
        mkdir(web, 0755);
        char idx[800];
        snprintf(idx, sizeof idx, "%s/index.html", web);
        FILE *f = fopen(idx, "w");
        ASSERT(f);
        fputs("<!doctype html><title>blush</title>\n", f);
        fclose(f);
        argv[n++] = "--http"; argv[n++] = "127.0.0.1:0";
        /* No test started here fetches the render assets, and preparing
         * them takes seconds a start under the sanitizers. */
        argv[n++] = "--render-assets"; argv[n++] = "off";
        argv[n++] = "--http-port-file"; argv[n++] = hpf;
        argv[n++] = "--web-root"; argv[n++] = web;
        more[nmore] = hpf; more_at[nmore++] = &sv->hport;
    }
    char upf[700];
    sv->uport = 0;
    if (srvtest_livelink_rig) {
        snprintf(upf, sizeof upf, "%s/livelink-port", test_tmpdir());
        argv[n++] = "--livelink"; argv[n++] = "127.0.0.1:0";
        argv[n++] = "--livelink-rig"; argv[n++] = srvtest_livelink_rig;
        argv[n++] = "--livelink-port-file"; argv[n++] = upf;
        more[nmore] = upf; more_at[nmore++] = &sv->uport;
    }
    for (int i = 0; extra && extra[i]; i++) {
        ASSERT(n < 63);
        argv[n++] = extra[i];
    }
    argv[n] = NULL;
    more[nmore] = NULL;
    int ports[4] = { 0 };
    char log[700];
    snprintf(log, sizeof log, "%s/blushd.log", test_tmpdir());
    test_blushd d;
    test_blushd_start(&d, &(test_blushd_spec){ .args = argv, .log = log, .port_file = portfile,
                                               .more_port_files = more, .more_ports = ports,
                                               .in_child = srvtest_in_child });
    sv->pid = d.pid;
    sv->port = d.port;
    snprintf(sv->log, sizeof sv->log, "%s", d.log);
    for (int i = 0; i < nmore; i++) *more_at[i] = ports[i];
}

static void start_server(server *sv) { start_server_args(sv, NULL, 0); }
/* start_server_args with the extra arguments in place:
 * start_server_with(&sv, 0, "--max-handles", "3"). */
#define start_server_with(sv, metrics, ...) \
    start_server_args(sv, (const char *const[]){ __VA_ARGS__, NULL }, metrics)

/* Waits for exit; returns the exit status or -1. */
static int wait_exit(pid_t pid, int timeout_ms)
{
    for (int i = 0; i < timeout_ms / 10; i++) {
        int st;
        if (waitpid(pid, &st, WNOHANG) == pid) return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
        usleep(10000);
    }
    kill(pid, SIGKILL);
    waitpid(pid, NULL, 0);
    return -2;
}

static void stop_server(server *sv)
{
    kill(sv->pid, SIGTERM);
    int rc = wait_exit(sv->pid, 10000);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "blushd exit status %d after SIGTERM (log %s)", rc, sv->log);
}

static long rss_kb(pid_t pid)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%d/status", (int)pid);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    long kb = -1;
    while (fgets(line, sizeof line, f))
        if (!strncmp(line, "VmRSS:", 6)) kb = atol(line + 6);
    fclose(f);
    return kb;
}

/* ------------------------------------------------------------------ */
/* A client                                                            */

typedef struct client {
    int fd;
    uint8_t *buf;
    size_t len, cap;
    size_t consumed; /* bytes of the last message, dropped on the next read */
    wire_msg m;
    uint32_t next_id;
} client;

static int cl_connect(client *c, int port)
{
    memset(c, 0, sizeof *c);
    c->fd = socket(AF_INET, SOCK_STREAM, 0);
    ASSERT(c->fd >= 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ASSERT(connect(c->fd, (struct sockaddr *)&a, sizeof a) == 0);
    int one = 1;
    setsockopt(c->fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    c->cap = 1 << 16;
    c->buf = malloc(c->cap);
    c->next_id = 100;
    return c->fd;
}

static void cl_close(client *c)
{
    if (c->fd >= 0) close(c->fd);
    c->fd = -1;
    free(c->buf);
    c->buf = NULL;
}

static void send_raw(client *c, const void *p, size_t n)
{
    const uint8_t *b = p;
    while (n) {
        ssize_t k = send(c->fd, b, n, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        ASSERT(k > 0);
        b += k;
        n -= (size_t)k;
    }
}

static uint32_t cl_send(client *c, wire_msg *m)
{
    if (!m->id) m->id = c->next_id++;
    uint8_t *b;
    size_t n;
    ASSERT_OK(wire_encode_alloc(m, &b, &n));
    send_raw(c, b, n);
    free(b);
    return m->id;
}

/* Next message within timeout_ms: 1, or 0 on timeout, -1 on EOF/reset. */
static int cl_recv(client *c, int timeout_ms)
{
    if (c->consumed) {
        memmove(c->buf, c->buf + c->consumed, c->len - c->consumed);
        c->len -= c->consumed;
        c->consumed = 0;
    }
    for (;;) {
        size_t used;
        int rc = wire_parse(c->buf, c->len, UINT32_MAX, &c->m, &used);
        if (rc < 0) test_fail_at(__FILE__, __LINE__, "server sent bad bytes: %s", wire_strerror(rc));
        if (rc == 1) { c->consumed = used; return 1; }
        if (c->m.has_header && WIRE_HEADER_SIZE + (size_t)c->m.length > c->cap) {
            c->cap = WIRE_HEADER_SIZE + (size_t)c->m.length;
            c->buf = realloc(c->buf, c->cap);
        }
        if (c->len == c->cap) { c->cap *= 2; c->buf = realloc(c->buf, c->cap); }
        struct pollfd p = { c->fd, POLLIN, 0 };
        int pr = poll(&p, 1, timeout_ms);
        if (pr == 0) return 0;
        ssize_t k = recv(c->fd, c->buf + c->len, c->cap - c->len, 0);
        if (k <= 0) return -1;
        c->len += (size_t)k;
    }
}

/* The next message that is not a FRAME (frames interleave freely). */
static int cl_reply(client *c, int timeout_ms)
{
    for (;;) {
        int rc = cl_recv(c, timeout_ms);
        if (rc != 1 || c->m.type != WIRE_FRAME) return rc;
    }
}

/* Reads until EOF or timeout_ms of silence into buf (NUL-terminated, at
 * most cap - 1 bytes): an HTTP answer, or what a server says before it
 * closes. Returns the byte count. */
static size_t cl_read_all(client *c, char *buf, size_t cap, int timeout_ms)
{
    size_t n = 0;
    while (n < cap - 1) {
        struct pollfd p = { c->fd, POLLIN, 0 };
        if (poll(&p, 1, timeout_ms) <= 0) break;
        ssize_t k = recv(c->fd, buf + n, cap - 1 - n, 0);
        if (k <= 0) break;
        n += (size_t)k;
    }
    buf[n] = 0;
    return n;
}

#define EXPECT_REPLY(c, typ, idv) do { \
    int _r = cl_reply(c, 5000); \
    if (_r != 1) test_fail_at(__FILE__, __LINE__, "no reply (rc %d), wanted %s", _r, wire_type_name(typ)); \
    if ((c)->m.type != (typ)) test_fail_at(__FILE__, __LINE__, "got %s (code %s: %.*s), wanted %s", \
        wire_type_name((c)->m.type), (c)->m.type == WIRE_ERROR ? wire_code_name((c)->m.u.error.code) : "-", \
        (c)->m.type == WIRE_ERROR ? (c)->m.u.error.message.len : 0, (c)->m.type == WIRE_ERROR ? (c)->m.u.error.message.ptr : "", \
        wire_type_name(typ)); \
    ASSERT_EQ_INT((c)->m.id, (idv)); } while (0)

#define EXPECT_ERROR(c, codev, idv) do { \
    EXPECT_REPLY(c, WIRE_ERROR, idv); \
    if ((c)->m.u.error.code != (codev)) test_fail_at(__FILE__, __LINE__, "error %s (%.*s), wanted %s", \
        wire_code_name((c)->m.u.error.code), (c)->m.u.error.message.len, (c)->m.u.error.message.ptr, wire_code_name(codev)); \
    } while (0)

/* The reply to what `sent` sends: `sent` is an expression that sends one
 * request and yields its id (cl_send, send_state, subscribe_req ...), so a
 * request and the answer it must get read as one line. */
#define EXPECT_REPLY_TO(c, sent, typ) do { uint32_t _sent = (sent); EXPECT_REPLY(c, typ, _sent); } while (0)
#define EXPECT_ERROR_TO(c, sent, codev) do { uint32_t _sent = (sent); EXPECT_ERROR(c, codev, _sent); } while (0)

/* Sends m under a fresh id (m may have been sent before). */
static uint32_t cl_request(client *c, wire_msg *m)
{
    m->id = 0;
    return cl_send(c, m);
}

/* Expects EOF (after any messages) within timeout. */
static void expect_closed(client *c, int timeout_ms)
{
    for (;;) {
        int rc = cl_recv(c, timeout_ms);
        if (rc == -1) return;
        if (rc == 0) test_fail_at(__FILE__, __LINE__, "connection still open");
    }
}

static int hello_as(client *c, int port, const char *token)
{
    cl_connect(c, port);
    wire_msg m = { .type = WIRE_HELLO, .id = 1 };
    memcpy(m.u.hello.magic, "BLSH", 4);
    m.u.hello.major = 1;
    m.u.hello.token = wire_cstr(token);
    m.u.hello.client_name = wire_cstr("test");
    cl_send(c, &m);
    int rc = cl_reply(c, 5000);
    ASSERT_EQ_INT(rc, 1);
    if (c->m.type != WIRE_WELCOME) return -(int)c->m.u.error.code;
    return c->m.u.welcome.role;
}

static void hello(client *c, int port) { ASSERT_EQ_INT(hello_as(c, port, "any"), WIRE_ROLE_OPERATOR); }

/* Connected and past WELCOME with token `tok`, which must give `role`. */
static void login(client *c, int port, const char *tok, int role) { ASSERT_EQ_INT(hello_as(c, port, tok), role); }

/* Closes with a RST instead of a FIN (an abrupt peer). */
static void reset_close(client *c)
{
    struct linger l = { 1, 0 };
    setsockopt(c->fd, SOL_SOCKET, SO_LINGER, &l, sizeof l);
    cl_close(c);
}

static uint32_t do_open(client *c, const char *subject, const char *instance)
{
    wire_msg m = { .type = WIRE_OPEN };
    m.u.open.subject = wire_cstr(subject);
    m.u.open.instance = wire_cstr(instance);
    EXPECT_REPLY_TO(c, cl_send(c, &m), WIRE_OPENED);
    return c->m.u.opened.handle;
}

/* c past WELCOME as operator with `subject` open (its private instance);
 * returns the handle. */
static uint32_t hello_open(client *c, int port, const char *subject)
{
    hello(c, port);
    return do_open(c, subject, "");
}

/* A case's usual start: blushd with the defaults, then hello_open. */
static uint32_t start_open(server *sv, client *c, const char *subject)
{
    start_server(sv);
    return hello_open(c, sv->port, subject);
}

/* Whether LIST on c names `name`. */
static int subject_listed(client *c, const char *name)
{
    wire_msg m = { .type = WIRE_LIST };
    EXPECT_REPLY_TO(c, cl_send(c, &m), WIRE_SUBJECTS);
    wire_subjects_iter it;
    wire_subject_info e;
    wire_subjects_iter_init(&it, &c->m.u.subjects);
    int found = 0;
    while (wire_subjects_next(&it, &e) == 1) found |= wire_str_eq(e.name, name);
    return found;
}

static uint32_t send_state(client *c, uint32_t handle, uint32_t seq, float g, int n, const char **names,
                           const float *w, int ack)
{
    wire_msg m = { .type = WIRE_SET_STATE, .flags = ack ? WIRE_FLAG_ACK : 0 };
    m.u.set_state.handle = handle;
    m.u.set_state.seq = seq;
    m.u.set_state.global_scale = g;
    m.u.set_state.n = (uint16_t)n;
    for (int i = 0; i < n; i++) {
        m.u.set_state.w[i].basis = wire_cstr(names[i]);
        m.u.set_state.w[i].weight = w[i];
    }
    return cl_send(c, &m);
}

static void set_state_ok(client *c, uint32_t handle, uint32_t seq, float g, int n, const char **names, const float *w)
{
    uint32_t id = send_state(c, handle, seq, g, n, names, w, 1);
    EXPECT_REPLY(c, WIRE_OK, id);
}

static uint32_t subscribe_req(client *c, uint32_t handle, int content, int enc, int w, int h, int fps, int q)
{
    wire_msg m = { .type = WIRE_SUBSCRIBE };
    m.u.subscribe = (wire_subscribe){ .handle = handle, .content = (uint8_t)content, .encoding = (uint8_t)enc,
                                      .width = (uint16_t)w, .height = (uint16_t)h, .max_fps = (uint16_t)fps,
                                      .quality = (uint8_t)q };
    return cl_send(c, &m);
}

static uint32_t subscribe(client *c, uint32_t handle, int content, int enc, int w, int h, int fps)
{
    uint32_t id = subscribe_req(c, handle, content, enc, w, h, fps, 0);
    EXPECT_REPLY(c, WIRE_SUBSCRIBED, id);
    return c->m.u.subscribed.stream;
}

static void ping_ok(client *c)
{
    wire_msg m = { .type = WIRE_PING, .u.ping.client_time = 0x1234 };
    uint32_t id = cl_send(c, &m);
    EXPECT_REPLY(c, WIRE_PONG, id);
    ASSERT(c->m.u.pong.client_time == 0x1234);
    ASSERT(c->m.u.pong.server_time > 0);
}

/* Sends raw bytes b on c, then wants ERROR `code` with `id`; then a close
 * when `closes`, else the connection still answers a PING. */
static void expect_answer(client *c, const uint8_t *b, size_t n, int code, uint32_t id, int closes)
{
    send_raw(c, b, n);
    EXPECT_ERROR(c, code, id);
    if (closes) expect_closed(c, 3000);
    else ping_ok(c);
}

/* Raw bytes b as a fresh connection's first words: ERROR `code` with `id`,
 * then a close. */
static void pre_welcome(const server *sv, const uint8_t *b, size_t n, int code, uint32_t id)
{
    client c;
    cl_connect(&c, sv->port);
    expect_answer(&c, b, n, code, id, 1);
    cl_close(&c);
}

/* The next FRAME of `stream`, copied out. */
typedef struct frame {
    wire_frame f;
    uint8_t *data;
} frame;

static int next_frame(client *c, uint32_t stream, frame *out, int timeout_ms)
{
    for (;;) {
        int rc = cl_recv(c, timeout_ms);
        if (rc != 1) return rc;
        if (c->m.type != WIRE_FRAME) test_fail_at(__FILE__, __LINE__, "unexpected %s", wire_type_name(c->m.type));
        if (c->m.u.frame.stream != stream) continue;
        out->f = c->m.u.frame;
        out->data = malloc(out->f.data_len + 1);
        memcpy(out->data, out->f.data, out->f.data_len);
        out->f.data = out->data;
        ASSERT_EQ_INT(c->m.id, stream);
        return 1;
    }
}

/* The frame wait: the next FRAME of `stream` into *out (the caller frees
 * out->data), or the case fails at the caller's line. */
#define EXPECT_FRAME(c, stream, out, timeout_ms) do { \
    int _fr = next_frame(c, stream, out, timeout_ms); \
    if (_fr != 1) test_fail_at(__FILE__, __LINE__, "no FRAME of stream %u within %d ms (rc %d)", \
        (unsigned)(stream), (int)(timeout_ms), _fr); } while (0)
/* Waits for the next FRAME of `stream` and drops it. */
#define DROP_FRAME(c, stream, timeout_ms) do { frame _drop; EXPECT_FRAME(c, stream, &_drop, timeout_ms); \
    free(_drop.data); } while (0)

/* The whole /metrics answer (status line, head and text), in a static
 * buffer that the next call reuses. */
static char *scrape_all(int mport)
{
    static char body[1 << 17];
    client m;
    cl_connect(&m, mport);
    const char *req = "GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n";
    send_raw(&m, req, strlen(req));
    cl_read_all(&m, body, sizeof body, 3000);
    cl_close(&m);
    ASSERT_STR_CONTAINS(body, "HTTP/1.1 200 OK");
    return body;
}

static long scrape(int mport, const char *metric)
{
    char *body = scrape_all(mport);
    char key[128];
    snprintf(key, sizeof key, "\n%s ", metric);
    char *at = strstr(body, key);
    if (!at) test_fail_at(__FILE__, __LINE__, "metric %s missing in:\n%s", metric, body);
    return atol(at + strlen(key));
}

/* One HTTP exchange: sends req as it is, reads until EOF or timeout_ms of
 * silence. Returns the status code, 0 for bytes that are not an HTTP
 * status line, -1 for EOF or a reset with no bytes at all. */
static int http_exchange(int port, const char *req, char *body, size_t cap, int timeout_ms)
{
    client m;
    cl_connect(&m, port);
    if (req && *req) send(m.fd, req, strlen(req), MSG_NOSIGNAL);
    size_t n = cl_read_all(&m, body, cap, timeout_ms);
    cl_close(&m);
    if (n == 0) return -1;
    int code = 0;
    if (sscanf(body, "HTTP/1.%*d %d", &code) != 1) return 0;
    return code;
}

static int healthz(int mport)
{
    char body[4096];
    return http_exchange(mport, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n", body, sizeof body, 3000);
}

/* A connection opened without waiting (the server may not accept it at
 * once); -1 if the socket cannot be made. */
static int open_nonblocking(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK, 0);
    if (fd < 0) return -1;
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    if (connect(fd, (struct sockaddr *)&a, sizeof a) != 0 && errno != EINPROGRESS) { close(fd); return -1; }
    return fd;
}

/* Raises this process's soft descriptor limit to at least n (flood cases). */
static void raise_nofile(int n)
{
    struct rlimit rl;
    getrlimit(RLIMIT_NOFILE, &rl);
    if (rl.rlim_cur < (rlim_t)n) {
        rl.rlim_cur = rl.rlim_max < (rlim_t)n ? rl.rlim_max : (rlim_t)n;
        setrlimit(RLIMIT_NOFILE, &rl);
    }
}

/* The wait for bytes (or EOF) on a raw descriptor: the case fails at the
 * caller's line when fd stays silent for ms. */
#define EXPECT_READABLE(fd, ms) do { struct pollfd _p = { (fd), POLLIN, 0 }; \
    if (poll(&_p, 1, (ms)) != 1) test_fail_at(__FILE__, __LINE__, "fd %d silent for %d ms", (int)(fd), (int)(ms)); \
    } while (0)

static int log_contains(const server *sv, const char *needle)
{
    FILE *f = fopen(sv->log, "r");
    if (!f) return 0;
    char line[2048];
    int found = 0;
    while (!found && fgets(line, sizeof line, f)) found = strstr(line, needle) != NULL;
    fclose(f);
    return found;
}

/* Waits up to ms for a line in the server's log (a reload runs on a job
 * thread). */
static int wait_log(const server *sv, const char *needle, int ms)
{
    for (int i = 0; i < ms / 20; i++) {
        if (log_contains(sv, needle)) return 1;
        usleep(20000);
    }
    return log_contains(sv, needle);
}

/* ------------------------------------------------------------------ */
/* blushd run to its exit (start-up refusals)                          */

/* Runs `blushd ARGS 2>&1` (ARGS formatted) under `timeout 10`, so that a
 * server that starts where it should refuse fails the case instead of
 * hanging it. Returns the exit status; out holds what it said. */
static int blushd_exit_raw(char *out, size_t cap, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
/* The last command line blushd_exit ran, for failure messages. */
static char srvtest_last_cmd[4800];
static int blushd_exit_vraw(char *out, size_t cap, const char *pre, const char *fmt, va_list ap)
{
    char bin[600], args[3000];
    test_bin_path("blushd", bin, sizeof bin);
    vsnprintf(args, sizeof args, fmt, ap);
    snprintf(srvtest_last_cmd, sizeof srvtest_last_cmd, "timeout 10 %s %s%s 2>&1", bin, pre, args);
    return test_run_cmd(srvtest_last_cmd, out, cap);
}
static int blushd_exit_raw(char *out, size_t cap, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int rc = blushd_exit_vraw(out, cap, "", fmt, ap);
    va_end(ap);
    return rc;
}

/* The same with the program's subjects folder and a loopback listener
 * first: `--subjects DIR --listen 127.0.0.1:0 ARGS`. */
static int blushd_exit(char *out, size_t cap, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int blushd_exit(char *out, size_t cap, const char *fmt, ...)
{
    if (!subjects_dir[0]) make_subjects();
    char pre[800];
    snprintf(pre, sizeof pre, "--subjects %s --listen 127.0.0.1:0 ", subjects_dir);
    va_list ap;
    va_start(ap, fmt);
    int rc = blushd_exit_vraw(out, cap, pre, fmt, ap);
    va_end(ap);
    return rc;
}

/* blushd with the subjects and loopback listener and ARGS (printf-style
 * after want) must exit with `status` saying `want` (NULL: anything); the
 * case fails at the caller's line naming the command and what blushd
 * said. */
#define EXPECT_BLUSHD_EXIT(status, want, ...) do { \
    static char _out[8192]; \
    int _st = blushd_exit(_out, sizeof _out, __VA_ARGS__); \
    srvtest_check_exit(__FILE__, __LINE__, _st, (status), (want), 0, _out); } while (0)
/* The same without the defaults: the arguments as given. */
#define EXPECT_BLUSHD_EXIT_RAW(status, want, ...) do { \
    static char _out[8192]; \
    int _st = blushd_exit_raw(_out, sizeof _out, __VA_ARGS__); \
    srvtest_check_exit(__FILE__, __LINE__, _st, (status), (want), 0, _out); } while (0)
/* A usage error (exit 2) saying `want`, found before blushd listens (its
 * log has no "listening" line). */
#define EXPECT_BLUSHD_REFUSED(want, ...) do { \
    static char _out[8192]; \
    int _st = blushd_exit(_out, sizeof _out, __VA_ARGS__); \
    srvtest_check_exit(__FILE__, __LINE__, _st, 2, (want), 1, _out); } while (0)

static void srvtest_check_exit(const char *file, int line, int st, int status, const char *want, int before_listening,
                               const char *out)
{
    if (st != status || (want && !strstr(out, want)) || (before_listening && strstr(out, "listening")))
        test_fail_at(file, line, "%s: exit %d, wanted %d saying \"%s\"%s; it said:\n%s", srvtest_last_cmd, st, status,
                     want ? want : "", before_listening ? " before listening" : "", out);
}

/* A tokens file of these n bytes stops blushd with exit 1, naming the
 * file and `where` (":LINE:", or "" for the file alone). */
static void expect_tokens_refused(const void *p, size_t n, const char *where)
{
    char path[700], want[800];
    snprintf(path, sizeof path, "%s/bad-tokens", test_tmpdir());
    test_write_file(path, p, n);
    snprintf(want, sizeof want, "%s%s", path, where);
    EXPECT_BLUSHD_EXIT(1, want, "--tokens %s", path);
}

/* ------------------------------------------------------------------ */
/* Bytes by hand (cases that send what the codec would refuse to write)  */

static size_t put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); return 2; }
static size_t put32(uint8_t *p, uint32_t v) { for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i)); return 4; }
static size_t putf(uint8_t *p, float f) { uint32_t v; memcpy(&v, &f, 4); return put32(p, v); }
static size_t putstr(uint8_t *p, const char *s, size_t n) { put16(p, (uint16_t)n); memcpy(p + 2, s, n); return 2 + n; }
static size_t putcstr(uint8_t *p, const char *s) { return putstr(p, s, strlen(s)); }

/* A v1 header in front of payload p (already at out + 12); the whole
 * message's length. */
static size_t frame_msg(uint8_t *out, uint16_t type, uint16_t flags, uint32_t id, size_t plen)
{
    put32(out, (uint32_t)plen);
    put16(out + 4, type);
    put16(out + 6, flags);
    put32(out + 8, id);
    return 12 + plen;
}

#pragma GCC diagnostic pop

#endif
