/* blushd's --http port as a black box, without a browser: the WebSocket
 * handshake, v1 messages in masked binary frames (whole and fragmented),
 * ping/pong, close, the size limits, protocol errors and their close
 * codes, roles and tokens, a shared instance seen over TCP and WebSocket
 * at once, and the static files (types, HEAD, 404 for traversal, hidden
 * files and symlinks). After each bad input a new connection must still
 * get a PONG. */
#include <errno.h>
#include <fcntl.h>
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
#include "test.h"
#include "wire.h"

#define OP_TOKEN "op-token-1"
#define VIEW_TOKEN "view-token-1"

/* ------------------------------------------------------------------ */
/* Server                                                              */

typedef struct server {
    pid_t pid;
    int port, http, mport;
    char dir[600];
    char log[700];
} server;

static void make_subject(const char *dir)
{
    rig_error err;
    rig_map neutral, t1;
    ASSERT_OK(rig_map_alloc(&neutral, 32, 32, &err));
    ASSERT_OK(rig_map_alloc(&t1, 32, 32, &err));
    for (int i = 0; i < 32 * 32; i++) {
        neutral.data[i] = 0.05f + 0.02f * (float)(i % 7) / 7.0f;
        t1.data[i] = neutral.data[i] + 0.05f * (float)((i / 32) % 5) / 5.0f;
    }
    rig_target tg[1] = { { "anger", &t1 } };
    rig_build_params p = { 0 };
    p.name = "ann";
    p.basis_width = 16;
    p.basis_height = 16;
    rig_subject *s = NULL;
    if (rig_subject_build(&neutral, NULL, tg, 1, &p, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "build: %s", err.msg);
    char path[800];
    snprintf(path, sizeof path, "%s/ann.exr", dir);
    if (rig_subject_write(path, s, &err) < 0) test_fail_at(__FILE__, __LINE__, "write: %s", err.msg);
    rig_subject_free(s);
    rig_map_free(&neutral);
    rig_map_free(&t1);
}

static void write_file(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    ASSERT(f);
    fputs(text, f);
    fclose(f);
}

static int read_port(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) return 0;
    int p = 0;
    if (fscanf(f, "%d", &p) != 1) p = 0;
    fclose(f);
    return p;
}

static void start(server *sv, const char *max_payload)
{
    memset(sv, 0, sizeof *sv);
    const char *t = test_tmpdir();
    char subj[700], web[700], tokens[700], pf[700], hpf[700], mpf[700], bin[600], path[800];
    snprintf(sv->dir, sizeof sv->dir, "%s", t);
    snprintf(subj, sizeof subj, "%s/subjects", t);
    snprintf(web, sizeof web, "%s/web", t);
    mkdir(subj, 0755);
    mkdir(web, 0755);
    make_subject(subj);
    snprintf(path, sizeof path, "%s/index.html", web);
    write_file(path, "<!doctype html><title>t</title>\n");
    snprintf(path, sizeof path, "%s/app.js", web);
    write_file(path, "export const x = 1;\n");
    snprintf(path, sizeof path, "%s/.secret.txt", web);
    write_file(path, "hidden\n");
    snprintf(path, sizeof path, "%s/outside.txt", t);
    write_file(path, "outside\n");
    char lnk[800];
    snprintf(lnk, sizeof lnk, "%s/link.txt", web);
    ASSERT(symlink(path, lnk) == 0);
    snprintf(tokens, sizeof tokens, "%s/tokens", t);
    write_file(tokens, "operator " OP_TOKEN " director\nviewer " VIEW_TOKEN " actor\n");
    snprintf(pf, sizeof pf, "%s/port", t);
    snprintf(hpf, sizeof hpf, "%s/http-port", t);
    snprintf(mpf, sizeof mpf, "%s/metrics-port", t);
    snprintf(sv->log, sizeof sv->log, "%s/blushd.log", t);
    test_bin_path("blushd", bin, sizeof bin);
    const char *argv[] = { bin, "--subjects", subj, "--tokens", tokens, "--listen", "127.0.0.1:0", "--port-file", pf,
                           "--http", "127.0.0.1:0", "--render-assets", "off", "--http-port-file", hpf, "--web-root", web, "--metrics",
                           "127.0.0.1:0", "--metrics-port-file", mpf, "--threads", "1", "--max-payload",
                           max_payload, "--handshake-timeout", "3000", NULL };
    fflush(NULL);
    pid_t pid = fork();
    ASSERT(pid >= 0);
    if (pid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        int fd = open(sv->log, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) { dup2(fd, 2); dup2(fd, 1); close(fd); }
        execv(bin, (char *const *)argv);
        _exit(127);
    }
    sv->pid = pid;
    /* Up to 30 s: with --http blushd prepares the render assets at start,
     * which takes seconds under TSan on a loaded machine (a wait, not a
     * timing check: an early exit fails at once). */
    for (int i = 0; i < 3000; i++) {
        sv->port = read_port(pf);
        sv->http = read_port(hpf);
        sv->mport = read_port(mpf);
        if (sv->port && sv->http && sv->mport) return;
        int st;
        if (waitpid(pid, &st, WNOHANG) == pid) test_fail_at(__FILE__, __LINE__, "blushd exited early (see %s)", sv->log);
        usleep(10000);
    }
    test_fail_at(__FILE__, __LINE__, "blushd did not start");
}

static void stop(server *sv)
{
    kill(sv->pid, SIGTERM);
    for (int i = 0; i < 1000; i++) {
        int st;
        if (waitpid(sv->pid, &st, WNOHANG) == sv->pid) {
            if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) test_fail_at(__FILE__, __LINE__, "blushd exit %d", st);
            return;
        }
        usleep(10000);
    }
    kill(sv->pid, SIGKILL);
    test_fail_at(__FILE__, __LINE__, "blushd did not stop");
}

/* ------------------------------------------------------------------ */
/* Sockets                                                             */

static int tcp_connect(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    ASSERT(fd >= 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port), .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ASSERT(connect(fd, (struct sockaddr *)&a, sizeof a) == 0);
    int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    return fd;
}

static void send_all(int fd, const void *p, size_t n)
{
    const uint8_t *b = p;
    while (n) {
        ssize_t k = send(fd, b, n, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        ASSERT(k > 0);
        b += k;
        n -= (size_t)k;
    }
}

/* Reads exactly n bytes within timeout_ms; returns n, or fewer at EOF. */
static size_t recv_n(int fd, void *p, size_t n, int timeout_ms)
{
    uint8_t *b = p;
    size_t got = 0;
    while (got < n) {
        struct pollfd pf = { fd, POLLIN, 0 };
        int r = poll(&pf, 1, timeout_ms);
        if (r <= 0) test_fail_at(__FILE__, __LINE__, "timeout reading (%zu of %zu bytes)", got, n);
        ssize_t k = recv(fd, b + got, n - got, 0);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) break;
        got += (size_t)k;
    }
    return got;
}

/* An HTTP response head (and up to `body` bytes of body) as text. */
static void http_exchange(int port, const char *req, char *out, size_t cap)
{
    int fd = tcp_connect(port);
    send_all(fd, req, strlen(req));
    size_t n = 0;
    for (;;) {
        struct pollfd pf = { fd, POLLIN, 0 };
        if (poll(&pf, 1, 3000) <= 0) test_fail_at(__FILE__, __LINE__, "no HTTP response to %.40s", req);
        ssize_t k = recv(fd, out + n, cap - 1 - n, 0);
        if (k <= 0) break;
        n += (size_t)k;
        if (n >= cap - 1) break;
    }
    out[n] = 0;
    close(fd);
}

/* ------------------------------------------------------------------ */
/* A WebSocket client                                                  */

typedef struct wsc {
    int fd;
    uint8_t buf[1 << 20];
    size_t len;
    uint32_t next_id;
} wsc;

static wsc *ws_open_ex(int port, const char *extra, char *resp, size_t cap)
{
    wsc *c = calloc(1, sizeof *c);
    c->fd = tcp_connect(port);
    c->next_id = 1;
    char req[1024];
    snprintf(req, sizeof req,
             "GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n%s\r\n",
             extra);
    send_all(c->fd, req, strlen(req));
    /* Read byte by byte up to the end of the head, so frames stay unread. */
    size_t n = 0;
    while (n < cap - 1) {
        if (recv_n(c->fd, resp + n, 1, 3000) != 1) break;
        n++;
        resp[n] = 0;
        if (n >= 4 && !memcmp(resp + n - 4, "\r\n\r\n", 4)) break;
    }
    resp[n] = 0;
    return c;
}

static wsc *ws_open(int port)
{
    char resp[2048];
    wsc *c = ws_open_ex(port, "Sec-WebSocket-Version: 13\r\n", resp, sizeof resp);
    ASSERT_STR_CONTAINS(resp, "HTTP/1.1 101 Switching Protocols\r\n");
    ASSERT_STR_CONTAINS(resp, "Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n");
    return c;
}

static void ws_close_fd(wsc *c)
{
    close(c->fd);
    free(c);
}

/* One masked client frame. */
static void ws_send(wsc *c, int opcode, int fin, const void *p, size_t n)
{
    uint8_t mask[4] = { (uint8_t)rand(), (uint8_t)rand(), 0x5a, (uint8_t)n };
    uint8_t *f = malloc(WS_HEAD_MAX + n);
    size_t h = ws_frame_head_write(f, opcode, fin, n, mask);
    memcpy(f + h, p, n);
    ws_mask(f + h, n, mask, 0);
    send_all(c->fd, f, h + n);
    free(f);
}

/* One v1 message as one binary message. */
static void ws_send_msg(wsc *c, wire_msg *m)
{
    if (!m->id) m->id = c->next_id++;
    uint8_t *b;
    size_t n;
    ASSERT_OK(wire_encode_alloc(m, &b, &n));
    ws_send(c, WS_OP_BINARY, 1, b, n);
    free(b);
}

/* Next server frame: returns its opcode (-1 at EOF), payload in *p (a
 * view into c->buf valid until the next call), *n its length. */
static int ws_recv(wsc *c, uint8_t **p, size_t *n)
{
    uint8_t h[10];
    if (recv_n(c->fd, h, 2, 5000) != 2) return -1;
    ASSERT_EQ_INT(h[1] & 0x80, 0); /* servers never mask */
    ASSERT_EQ_INT(h[0] & 0x70, 0);
    size_t hl = (h[1] & 0x7F) == 126 ? 4 : (h[1] & 0x7F) == 127 ? 10 : 2;
    if (hl > 2) ASSERT_EQ_INT(recv_n(c->fd, h + 2, hl - 2, 5000), hl - 2);
    ws_frame f;
    ASSERT_EQ_INT(ws_frame_head_parse(h, hl, &f), 1);
    ASSERT(f.fin); /* blushd never fragments */
    ASSERT_LE(f.length, sizeof c->buf);
    ASSERT_EQ_INT(recv_n(c->fd, c->buf, (size_t)f.length, 5000), f.length);
    *p = c->buf;
    *n = (size_t)f.length;
    return f.opcode;
}

/* Next v1 message (skipping FRAMEs unless want_frame); fails on anything
 * but a binary message holding exactly one v1 message. */
static void ws_recv_msg(wsc *c, wire_msg *m, int want_frame)
{
    for (;;) {
        uint8_t *p;
        size_t n;
        int op = ws_recv(c, &p, &n);
        if (op != WS_OP_BINARY) test_fail_at(__FILE__, __LINE__, "expected a binary message, got opcode %d", op);
        size_t used = 0;
        ASSERT_EQ_INT(wire_parse(p, n, UINT32_MAX, m, &used), 1);
        ASSERT_EQ_INT(used, n);
        if (m->type == WIRE_FRAME && !want_frame) continue;
        return;
    }
}

/* Expects a close frame with this code, then EOF. */
static void expect_close(wsc *c, int code)
{
    uint8_t *p;
    size_t n;
    int op;
    wire_msg m;
    while ((op = ws_recv(c, &p, &n)) == WS_OP_BINARY) {
        size_t used;
        ASSERT_EQ_INT(wire_parse(p, n, UINT32_MAX, &m, &used), 1);
    }
    ASSERT_EQ_INT(op, WS_OP_CLOSE);
    ASSERT_GE(n, 2);
    ASSERT_EQ_INT(p[0] << 8 | p[1], code);
    char tmp[16];
    ASSERT_EQ_INT(recv_n(c->fd, tmp, sizeof tmp, 5000), 0);
}

static wire_msg hello_msg(const char *token)
{
    wire_msg m = { .type = WIRE_HELLO };
    memcpy(m.u.hello.magic, WIRE_MAGIC, 4);
    m.u.hello.major = 1;
    m.u.hello.token = wire_cstr(token);
    m.u.hello.client_name = wire_cstr("ws-test");
    return m;
}

static wsc *ws_hello(int port, const char *token, int want_role)
{
    wsc *c = ws_open(port);
    wire_msg h = hello_msg(token), r;
    ws_send_msg(c, &h);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_WELCOME);
    ASSERT_EQ_INT(r.id, h.id);
    ASSERT_EQ_INT(r.u.welcome.role, want_role);
    return c;
}

static void ping_ok(wsc *c)
{
    wire_msg m = { .type = WIRE_PING }, r;
    m.u.ping.client_time = 0x1122334455667788ull;
    ws_send_msg(c, &m);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_PONG);
    ASSERT_EQ_INT(r.id, m.id);
    ASSERT(r.u.pong.client_time == 0x1122334455667788ull);
}

/* The server still serves a fresh WebSocket client. */
static void still_alive(server *sv)
{
    wsc *c = ws_hello(sv->http, OP_TOKEN, WIRE_ROLE_OPERATOR);
    ping_ok(c);
    ws_close_fd(c);
}

/* ------------------------------------------------------------------ */
/* Cases                                                               */

static void test_handshake_and_session(void)
{
    server sv;
    start(&sv, "8192");
    char resp[2048];
    /* The subprotocol is confirmed when offered. */
    wsc *c = ws_open_ex(sv.http, "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: x, blush.v1\r\n", resp, sizeof resp);
    ASSERT_STR_CONTAINS(resp, "HTTP/1.1 101 ");
    ASSERT_STR_CONTAINS(resp, "Sec-WebSocket-Protocol: blush.v1\r\n");
    wire_msg h = hello_msg(OP_TOKEN), r;
    ws_send_msg(c, &h);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_WELCOME);
    ASSERT_EQ_INT(r.u.welcome.max_payload, 8192);
    wire_msg l = { .type = WIRE_LIST };
    ws_send_msg(c, &l);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_SUBJECTS);
    ASSERT_EQ_INT(r.u.subjects.n, 1);
    wire_msg o = { .type = WIRE_OPEN };
    o.u.open.subject = wire_cstr("ann");
    o.u.open.instance = wire_cstr("stage");
    ws_send_msg(c, &o);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_OPENED);
    uint32_t handle = r.u.opened.handle;
    wire_msg s = { .type = WIRE_SUBSCRIBE };
    s.u.subscribe = (wire_subscribe){ .handle = handle, .content = WIRE_CONTENT_HEMOGLOBIN, .encoding = WIRE_ENC_F32 };
    ws_send_msg(c, &s);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_SUBSCRIBED);
    uint32_t stream = r.u.subscribed.stream;
    ws_recv_msg(c, &r, 1);
    ASSERT_EQ_INT(r.type, WIRE_FRAME);
    ASSERT_EQ_INT(r.u.frame.stream, stream);
    ASSERT_EQ_INT(r.u.frame.data_len, 32 * 32 * 4); /* a 4 KiB frame: a 16-bit length */
    ping_ok(c);

    /* A TCP operator on the same shared instance: its state reaches the
     * WebSocket stream, with its seq. */
    int fd = tcp_connect(sv.port);
    uint8_t out[512];
    size_t n;
    wire_msg th = hello_msg(OP_TOKEN);
    th.id = 1;
    ASSERT_OK(wire_encode(&th, out, sizeof out, &n));
    send_all(fd, out, n);
    wire_msg to = o;
    to.id = 2;
    ASSERT_OK(wire_encode(&to, out, sizeof out, &n));
    send_all(fd, out, n);
    wire_msg ss = { .type = WIRE_SET_STATE, .id = 3 };
    ss.u.set_state.handle = 1;
    ss.u.set_state.seq = 77;
    ss.u.set_state.global_scale = 1.0f;
    ss.u.set_state.n = 1;
    ss.u.set_state.w[0].basis = wire_cstr("anger");
    ss.u.set_state.w[0].weight = 0.75f;
    ASSERT_OK(wire_encode(&ss, out, sizeof out, &n));
    send_all(fd, out, n);
    for (int i = 0; i < 20; i++) {
        ws_recv_msg(c, &r, 1);
        if (r.type == WIRE_FRAME && r.u.frame.state_seq == 77) break;
    }
    ASSERT_EQ_INT(r.type, WIRE_FRAME);
    ASSERT_EQ_INT(r.u.frame.state_seq, 77);
    close(fd);

    /* BYE: the server closes with 1000. */
    wire_msg bye = { .type = WIRE_BYE };
    ws_send_msg(c, &bye);
    expect_close(c, WS_CLOSE_NORMAL);
    ws_close_fd(c);

    /* The metrics count the upgrade; the port file was written. */
    char big[16384];
    http_exchange(sv.mport, "GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n", big, sizeof big);
    ASSERT_STR_CONTAINS(big, "blush_websocket_upgrades_total 1");
    stop(&sv);
}

static void test_fragmented_and_ping(void)
{
    server sv;
    start(&sv, "8192");
    wsc *c = ws_open(sv.http);
    wire_msg h = hello_msg(OP_TOKEN);
    h.id = 5;
    uint8_t b[256];
    size_t n;
    ASSERT_OK(wire_encode(&h, b, sizeof b, &n));
    /* HELLO in three fragments with a ping between them. */
    ws_send(c, WS_OP_BINARY, 0, b, 3);
    ws_send(c, WS_OP_PING, 1, "abc", 3);
    ws_send(c, WS_OP_CONT, 0, b + 3, 10);
    ws_send(c, WS_OP_CONT, 1, b + 13, n - 13);
    uint8_t *p;
    size_t k;
    ASSERT_EQ_INT(ws_recv(c, &p, &k), WS_OP_PONG);
    ASSERT(k == 3 && !memcmp(p, "abc", 3));
    wire_msg r;
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_WELCOME);
    ASSERT_EQ_INT(r.id, 5);
    /* An unsolicited pong is ignored; a ping with no payload is answered. */
    ws_send(c, WS_OP_PONG, 1, "zz", 2);
    ws_send(c, WS_OP_PING, 1, "", 0);
    ASSERT_EQ_INT(ws_recv(c, &p, &k), WS_OP_PONG);
    ASSERT_EQ_INT(k, 0);
    ping_ok(c);
    /* A close from the client is echoed, then the connection ends. */
    uint8_t cl[WS_CONTROL_MAX];
    size_t cn = ws_close_payload(cl, 4001, "done");
    ws_send(c, WS_OP_CLOSE, 1, cl, cn);
    expect_close(c, 4001);
    ws_close_fd(c);
    still_alive(&sv);
    stop(&sv);
}

static void test_limits(void)
{
    server sv;
    start(&sv, "8192");
    /* Before WELCOME: over 4096 + 12 is LIMIT and close 1009. */
    wsc *c = ws_open(sv.http);
    static uint8_t big[20000];
    wire_header hd = { 5000, WIRE_HELLO, 0, 9 };
    wire_header_write(big, &hd);
    ws_send(c, WS_OP_BINARY, 1, big, 5012);
    wire_msg r;
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_LIMIT);
    expect_close(c, WS_CLOSE_TOO_BIG);
    ws_close_fd(c);
    /* After WELCOME: max_payload (8192) + 12, whole or in fragments. */
    c = ws_hello(sv.http, OP_TOKEN, WIRE_ROLE_OPERATOR);
    hd = (wire_header){ 9000, WIRE_LIST, 0, 11 };
    wire_header_write(big, &hd);
    ws_send(c, WS_OP_BINARY, 0, big, 5000);
    ws_send(c, WS_OP_CONT, 1, big + 5000, 4012);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_LIMIT);
    ASSERT_EQ_INT(r.id, 11); /* the v1 header of the message had arrived */
    expect_close(c, WS_CLOSE_TOO_BIG);
    ws_close_fd(c);
    /* A v1 header declaring more than max_payload in a small message:
     * LIMIT from the v1 code, as over TCP. */
    c = ws_hello(sv.http, OP_TOKEN, WIRE_ROLE_OPERATOR);
    hd = (wire_header){ 100000, WIRE_LIST, 0, 12 };
    wire_header_write(big, &hd);
    ws_send(c, WS_OP_BINARY, 1, big, 12);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_LIMIT);
    ASSERT_EQ_INT(r.id, 12);
    expect_close(c, WS_CLOSE_NORMAL);
    ws_close_fd(c);
    /* Two v1 messages in one WebSocket message: MALFORMED, close 1002. */
    c = ws_hello(sv.http, OP_TOKEN, WIRE_ROLE_OPERATOR);
    uint8_t two[64];
    wire_msg p1 = { .type = WIRE_PING, .id = 21 };
    size_t n1, n2;
    ASSERT_OK(wire_encode(&p1, two, sizeof two, &n1));
    p1.id = 22;
    ASSERT_OK(wire_encode(&p1, two + n1, sizeof two - n1, &n2));
    ws_send(c, WS_OP_BINARY, 1, two, n1 + n2);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_MALFORMED);
    ASSERT_EQ_INT(r.id, 21);
    expect_close(c, WS_CLOSE_PROTOCOL);
    ws_close_fd(c);
    /* Half a v1 message in a WebSocket message: MALFORMED too. */
    c = ws_hello(sv.http, OP_TOKEN, WIRE_ROLE_OPERATOR);
    ws_send(c, WS_OP_BINARY, 1, two, 7);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_MALFORMED);
    expect_close(c, WS_CLOSE_PROTOCOL);
    ws_close_fd(c);
    still_alive(&sv);
    stop(&sv);
}

static void test_protocol_errors(void)
{
    server sv;
    start(&sv, "8192");
    /* An unmasked client frame: close 1002. */
    wsc *c = ws_open(sv.http);
    uint8_t raw[64];
    wire_msg h = hello_msg(OP_TOKEN);
    h.id = 1;
    size_t n;
    ASSERT_OK(wire_encode(&h, raw + 2, sizeof raw - 2, &n));
    raw[0] = 0x82;
    raw[1] = (uint8_t)n;
    send_all(c->fd, raw, n + 2);
    expect_close(c, WS_CLOSE_PROTOCOL);
    ws_close_fd(c);
    /* A text frame: close 1003. */
    c = ws_open(sv.http);
    ws_send(c, WS_OP_TEXT, 1, "hello", 5);
    expect_close(c, WS_CLOSE_UNSUPPORTED);
    ws_close_fd(c);
    /* A continuation with no message, after WELCOME: close 1002. */
    c = ws_hello(sv.http, OP_TOKEN, WIRE_ROLE_OPERATOR);
    ws_send(c, WS_OP_CONT, 1, "x", 1);
    expect_close(c, WS_CLOSE_PROTOCOL);
    ws_close_fd(c);
    /* A wrong token: ERROR AUTH, then a normal close. */
    c = ws_open(sv.http);
    wire_msg bad = hello_msg("nope"), r;
    ws_send_msg(c, &bad);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_AUTH);
    expect_close(c, WS_CLOSE_NORMAL);
    ws_close_fd(c);
    /* The viewer role is the viewer role here too. */
    c = ws_hello(sv.http, VIEW_TOKEN, WIRE_ROLE_VIEWER);
    wire_msg s = { .type = WIRE_SET_STATE };
    s.u.set_state.handle = 1;
    s.u.set_state.global_scale = 1.0f;
    ws_send_msg(c, &s);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_FORBIDDEN);
    ping_ok(c);
    ws_close_fd(c);
    /* No HELLO in time: ERROR LIMIT then a close (timeout 3 s here). */
    c = ws_open(sv.http);
    ws_recv_msg(c, &r, 0);
    ASSERT_EQ_INT(r.type, WIRE_ERROR);
    ASSERT_EQ_INT(r.u.error.code, WIRE_CODE_LIMIT);
    expect_close(c, WS_CLOSE_NORMAL);
    ws_close_fd(c);
    /* Garbage instead of a frame, then an abrupt disconnect mid-frame. */
    c = ws_open(sv.http);
    send_all(c->fd, "\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff", 14);
    expect_close(c, WS_CLOSE_PROTOCOL);
    ws_close_fd(c);
    c = ws_open(sv.http);
    send_all(c->fd, "\x82\xfe\x10\x00\x01\x02", 6);
    ws_close_fd(c);
    still_alive(&sv);
    stop(&sv);
}

static void test_http(void)
{
    server sv;
    start(&sv, "8192");
    char r[8192];
    /* A wrong version: 426 naming 13. */
    char resp[2048];
    wsc *c = ws_open_ex(sv.http, "Sec-WebSocket-Version: 8\r\n", resp, sizeof resp);
    ASSERT_STR_CONTAINS(resp, "HTTP/1.1 426 Upgrade Required\r\n");
    ASSERT_STR_CONTAINS(resp, "Sec-WebSocket-Version: 13\r\n");
    ws_close_fd(c);
    /* No key: 400. A plain GET of /ws: 426. */
    http_exchange(sv.http, "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 400 ");
    http_exchange(sv.http, "GET /ws HTTP/1.1\r\nHost: x\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 426 ");
    /* Files: the page, its script, HEAD. */
    http_exchange(sv.http, "GET / HTTP/1.1\r\nHost: x\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    ASSERT_STR_CONTAINS(r, "Content-Type: text/html; charset=utf-8\r\n");
    ASSERT_STR_CONTAINS(r, "Content-Length: 32\r\n");
    ASSERT_STR_CONTAINS(r, "X-Content-Type-Options: nosniff\r\n");
    ASSERT_STR_CONTAINS(r, "\r\n\r\n<!doctype html><title>t</title>\n");
    http_exchange(sv.http, "GET /app.js?v=1 HTTP/1.1\r\nHost: x\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "Content-Type: text/javascript; charset=utf-8\r\n");
    ASSERT_STR_CONTAINS(r, "export const x = 1;");
    http_exchange(sv.http, "HEAD /index.html HTTP/1.1\r\nHost: x\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 200 OK\r\n");
    ASSERT(strstr(r, "<!doctype") == NULL);
    /* Traversal, encoded traversal, hidden files, symlinks: 404. */
    static const char *bad[] = { "/../outside.txt", "/%2e%2e/outside.txt", "/..%2foutside.txt", "/.secret.txt",
                                 "/link.txt", "//etc/passwd", "/index.html/", "/./index.html" };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        char req[256];
        snprintf(req, sizeof req, "GET %s HTTP/1.1\r\nHost: x\r\n\r\n", bad[i]);
        http_exchange(sv.http, req, r, sizeof r);
        ASSERT_STR_CONTAINS(r, "HTTP/1.1 404 Not Found\r\n");
        ASSERT(strstr(r, "outside") == NULL && strstr(r, "hidden") == NULL);
    }
    http_exchange(sv.http, "GET http://x/index.html HTTP/1.1\r\nHost: x\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 404 ");
    /* Methods, malformed requests, an oversized head. */
    http_exchange(sv.http, "POST / HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nabc", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 405 ");
    ASSERT_STR_CONTAINS(r, "Allow: GET, HEAD\r\n");
    http_exchange(sv.http, "GARBAGE\r\n\r\n", r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 400 ");
    static char huge[12000];
    memset(huge, 'a', sizeof huge - 1);
    memcpy(huge, "GET / HTTP/1.1\r\nX: ", 19);
    http_exchange(sv.http, huge, r, sizeof r);
    ASSERT_STR_CONTAINS(r, "HTTP/1.1 431 ");
    still_alive(&sv);
    stop(&sv);
}

static const test_case cases[] = {
    TEST(test_handshake_and_session), TEST(test_fragmented_and_ping), TEST(test_limits),
    TEST(test_protocol_errors),       TEST(test_http),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
