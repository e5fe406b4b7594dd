/* The hostile battery: blushd as a black box against clients that mean
 * harm, across the wire protocol, HTTP and WebSocket, uploads, start-up
 * files and connection/resource exhaustion. Every case starts its own
 * server (tokens file, --metrics, --http, short timeouts), does its damage,
 * checks the answer PROTOCOL.md prescribes, and then run_hostile checks
 * that a fresh client still gets a FRAME, /healthz answers 200, SIGTERM
 * exits 0, and prints the server's RSS before and after. */
#include <sys/resource.h>
#include <sys/uio.h>

#include "srvtest.h"
#include "wire.h"

#define OP "op-secret-token"
#define VIEWER "viewer-secret-token"
#define ADMIN "admin-secret-token"

static char tokens_path[700];

static void start_battery(server *sv)
{
    snprintf(tokens_path, sizeof tokens_path, "%s/tokens", test_tmpdir());
    const char *t = "# battery\noperator " OP " desk\nviewer " VIEWER " screen\nadmin " ADMIN "\n";
    test_write_file(tokens_path, t, strlen(t));
    srvtest_http = 1;
    const char *extra[] = { "--tokens", tokens_path, "--handshake-timeout", "600", "--metrics-timeout", "600",
                            "--max-connections", "64", "--max-payload", "1048576", "--linger", "500",
                            "--shutdown-drain", "2000", "--metrics-max-connections", "8", NULL };
    start_server_args(sv, extra, 1);
}

/* ------------------------------------------------------------------ */
/* Bytes                                                               */

static size_t hello_bytes(uint8_t *out, const char *magic, uint16_t major, const char *tok, size_t toklen, uint32_t id)
{
    uint8_t *p = out + 12;
    memcpy(p, magic, 4);
    p += 4;
    p += put16(p, major);
    p += put16(p, 0);
    p += putstr(p, tok, toklen);
    p += putcstr(p, "hostile");
    return frame_msg(out, WIRE_HELLO, 0, id, (size_t)(p - (out + 12)));
}

static void post_welcome(server *sv, const char *tok, const uint8_t *b, size_t n, int code, uint32_t id, int closes)
{
    client c;
    login(&c, sv->port, tok, tok[0] == 'v' ? WIRE_ROLE_VIEWER : WIRE_ROLE_OPERATOR);
    expect_answer(&c, b, n, code, id, closes);
    cl_close(&c);
}

static long metric(server *sv, const char *name) { return scrape(sv->mport, name); }

/* ------------------------------------------------------------------ */
/* The runner                                                          */

static void check_recovered(server *sv)
{
    client c;
    int role = 0;
    /* Connections the case closed may still be lingering on the server
     * for a moment: retry the login briefly, never the checks after it. */
    for (int i = 0; i < 40; i++) {
        role = hello_as(&c, sv->port, OP);
        if (role == WIRE_ROLE_OPERATOR) break;
        cl_close(&c);
        usleep(50000);
    }
    ASSERT_EQ_INT(role, WIRE_ROLE_OPERATOR);
    uint32_t h = do_open(&c, "ann", "");
    uint32_t s = subscribe(&c, h, WIRE_CONTENT_HEMOGLOBIN, WIRE_ENC_F32, 0, 0, 0);
    frame f;
    EXPECT_FRAME(&c, s, &f, 5000);
    ASSERT_EQ_INT(f.f.data_len, 32 * 24 * 4);
    free(f.data);
    cl_close(&c);
    int code = 0;
    for (int i = 0; i < 40 && code != 200; i++) {
        code = healthz(sv->mport);
        if (code != 200) usleep(50000);
    }
    ASSERT_EQ_INT(code, 200);
}

typedef void (*hostile_fn)(server *sv);

static void run_hostile(const char *name, hostile_fn fn)
{
    signal(SIGPIPE, SIG_IGN);
    server sv;
    start_battery(&sv);
    long before = rss_kb(sv.pid);
    fn(&sv);
    check_recovered(&sv);
    long after = rss_kb(sv.pid);
    printf("  %-40s RSS %6ld -> %6ld KiB\n", name, before, after);
    stop_server(&sv);
}

#define H(fn) \
    static void fn(server *sv); \
    static void t_##fn(void) { run_hostile(#fn, fn); } \
    static void fn(server *sv)

/* ------------------------------------------------------------------ */
/* Before WELCOME                                                      */

static uint8_t B[1 << 21];

H(h_first_message_ping)
{
    uint8_t *p = B + 12;
    p += put32(p, 1);
    p += put32(p, 0);
    pre_welcome(sv, B, frame_msg(B, WIRE_PING, 0, 7, 8), WIRE_CODE_MALFORMED, 7);
}

H(h_first_message_over_4096)
{
    frame_msg(B, WIRE_HELLO, 0, 8, 5000);
    pre_welcome(sv, B, 12, WIRE_CODE_LIMIT, 8); /* the payload is never read */
}

H(h_bad_magic) { pre_welcome(sv, B, hello_bytes(B, "BLSX", 1, OP, strlen(OP), 9), WIRE_CODE_VERSION, 9); }
H(h_major_2) { pre_welcome(sv, B, hello_bytes(B, "BLSH", 2, OP, strlen(OP), 10), WIRE_CODE_VERSION, 10); }
H(h_wrong_token) { pre_welcome(sv, B, hello_bytes(B, "BLSH", 1, "nope-nope-nope", 14, 11), WIRE_CODE_AUTH, 11); }
H(h_empty_token) { pre_welcome(sv, B, hello_bytes(B, "BLSH", 1, "", 0, 12), WIRE_CODE_AUTH, 12); }
H(h_token_prefix) { pre_welcome(sv, B, hello_bytes(B, "BLSH", 1, OP, strlen(OP) - 1, 13), WIRE_CODE_AUTH, 13); }
H(h_token_with_nul_tail)
{
    char t[64];
    memcpy(t, OP, strlen(OP));
    t[strlen(OP)] = 0;
    pre_welcome(sv, B, hello_bytes(B, "BLSH", 1, t, strlen(OP) + 1, 14), WIRE_CODE_AUTH, 14);
}

H(h_token_overruns_payload)
{
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 15);
    put16(B + 12 + 8, 200); /* token length beyond the payload */
    pre_welcome(sv, B, n, WIRE_CODE_MALFORMED, 15);
}

H(h_empty_hello) { pre_welcome(sv, B, frame_msg(B, WIRE_HELLO, 0, 16, 0), WIRE_CODE_MALFORMED, 16); }
H(h_unknown_type_first) { pre_welcome(sv, B, frame_msg(B, 0x7777, 0, 17, 0), WIRE_CODE_MALFORMED, 17); }

H(h_http_on_v1_port)
{
    const char *r = "GET / HTTP/1.1\r\nHost: x\r\n\r\n";
    /* "GET " read as a length is far over 4096: LIMIT, then a close. */
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, r, strlen(r));
    ASSERT_EQ_INT(cl_reply(&c, 3000), 1);
    ASSERT_EQ_INT(c.m.type, WIRE_ERROR);
    ASSERT_EQ_INT(c.m.u.error.code, WIRE_CODE_LIMIT);
    expect_closed(&c, 3000);
    cl_close(&c);
}

H(h_tls_client_hello)
{
    static const uint8_t tls[] = { 0x16, 0x03, 0x01, 0x02, 0x00, 0x01, 0x00, 0x01, 0xfc, 0x03, 0x03, 0x00 };
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, tls, sizeof tls);
    ASSERT_EQ_INT(cl_reply(&c, 3000), 1);
    ASSERT_EQ_INT(c.m.u.error.code, WIRE_CODE_LIMIT);
    expect_closed(&c, 3000);
    cl_close(&c);
}

H(h_hello_byte_by_byte)
{
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 18);
    client c;
    cl_connect(&c, sv->port);
    for (size_t i = 0; i < n; i++) { send_raw(&c, B + i, 1); usleep(2000); }
    EXPECT_REPLY(&c, WIRE_WELCOME, 18);
    ping_ok(&c);
    cl_close(&c);
}

H(h_slowloris_hello)
{
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 19);
    client c;
    cl_connect(&c, sv->port);
    uint64_t t0 = (uint64_t)time(NULL);
    int closed = 0;
    for (size_t i = 0; i < n && !closed; i++) {
        if (send(c.fd, B + i, 1, MSG_NOSIGNAL) != 1) closed = 1;
        struct pollfd p = { c.fd, POLLIN, 0 };
        if (poll(&p, 1, 100) > 0) closed = 1; /* the timeout's LIMIT or EOF */
    }
    ASSERT(closed);
    expect_closed(&c, 3000);
    ASSERT_LE((uint64_t)time(NULL) - t0, 3);
    cl_close(&c);
}

H(h_silent_connection)
{
    client c;
    cl_connect(&c, sv->port);
    int r = cl_recv(&c, 2000);
    if (r == 1) { ASSERT_EQ_INT(c.m.type, WIRE_ERROR); ASSERT_EQ_INT(c.m.u.error.code, WIRE_CODE_LIMIT); }
    else ASSERT_EQ_INT(r, -1);
    expect_closed(&c, 2000);
    cl_close(&c);
}

H(h_pipelined_after_hello)
{
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 20);
    n += frame_msg(B + n, WIRE_LIST, 0, 21, 0);
    uint8_t *p = B + n + 12;
    put32(p, 5); put32(p + 4, 0);
    n += frame_msg(B + n, WIRE_PING, 0, 22, 8);
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, B, n);
    EXPECT_REPLY(&c, WIRE_WELCOME, 20);
    EXPECT_REPLY(&c, WIRE_SUBJECTS, 21);
    EXPECT_REPLY(&c, WIRE_PONG, 22);
    cl_close(&c);
}

H(h_failed_hello_discards_pipeline)
{
    size_t n = hello_bytes(B, "BLSH", 1, "wrong-token-here", 16, 23);
    uint8_t *p = B + n + 12;
    put32(p, 5); put32(p + 4, 0);
    n += frame_msg(B + n, WIRE_PING, 0, 24, 8);
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, B, n);
    EXPECT_ERROR(&c, WIRE_CODE_AUTH, 23);
    expect_closed(&c, 3000); /* and no PONG before the close */
    cl_close(&c);
}

H(h_hello_trailing_bytes)
{
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 25);
    uint32_t plen = (uint32_t)(n - 12) + 100;
    memset(B + n, 0xab, 100);
    put32(B, plen);
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, B, 12 + plen);
    EXPECT_REPLY(&c, WIRE_WELCOME, 25);
    ping_ok(&c);
    cl_close(&c);
}

H(h_hello_exactly_4096)
{
    hello_bytes(B, "BLSH", 1, OP, strlen(OP), 26);
    memset(B + 12 + 4 + 4 + 2 + strlen(OP) + 2 + 7, 0, 4096);
    put32(B, 4096);
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, B, 12 + 4096);
    EXPECT_REPLY(&c, WIRE_WELCOME, 26);
    cl_close(&c);
}

H(h_half_header_then_close)
{
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, "\x20\0\0\0\x01\0", 6);
    cl_close(&c);
}

H(h_reset_mid_hello)
{
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 27);
    client c;
    cl_connect(&c, sv->port);
    send_raw(&c, B, n / 2);
    usleep(20000);
    reset_close(&c);
}

H(h_second_hello)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    expect_answer(&c, B, hello_bytes(B, "BLSH", 1, OP, strlen(OP), 28), WIRE_CODE_UNSUPPORTED, 28, 0);
    cl_close(&c);
}

/* ------------------------------------------------------------------ */
/* After WELCOME                                                       */

H(w_unknown_type) { post_welcome(sv, OP, B, frame_msg(B, 200, 0, 30, 0), WIRE_CODE_UNSUPPORTED, 30, 0); }
H(w_client_sends_frame) { post_welcome(sv, OP, B, frame_msg(B, WIRE_FRAME, 0, 31, 0), WIRE_CODE_UNSUPPORTED, 31, 0); }
H(w_client_sends_error) { post_welcome(sv, OP, B, frame_msg(B, WIRE_ERROR, 0, 32, 0), WIRE_CODE_UNSUPPORTED, 32, 0); }

H(w_payload_over_max)
{
    frame_msg(B, WIRE_PING, 0, 33, 2u << 20);
    post_welcome(sv, OP, B, 12, WIRE_CODE_LIMIT, 33, 1);
}

H(w_length_u32_max)
{
    frame_msg(B, WIRE_OPEN, 0, 34, 0xffffffffu);
    post_welcome(sv, OP, B, 12, WIRE_CODE_LIMIT, 34, 1);
}

H(w_garbage_ff)
{
    memset(B, 0xff, 64);
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    send_raw(&c, B, 64);
    EXPECT_ERROR(&c, WIRE_CODE_LIMIT, 0xffffffffu);
    expect_closed(&c, 3000);
    cl_close(&c);
}

static size_t open_bytes(uint8_t *out, const char *subj, size_t sl, const char *inst, uint32_t id)
{
    uint8_t *p = out + 12;
    p += putstr(p, subj, sl);
    p += putcstr(p, inst);
    return frame_msg(out, WIRE_OPEN, 0, id, (size_t)(p - out - 12));
}

H(w_open_truncated_string)
{
    uint8_t *p = B + 12;
    p += put16(p, 40);
    memcpy(p, "ann", 3);
    post_welcome(sv, OP, B, frame_msg(B, WIRE_OPEN, 0, 35, 5), WIRE_CODE_MALFORMED, 35, 1);
}

H(w_open_unknown_subject) { post_welcome(sv, VIEWER, B, open_bytes(B, "zoe", 3, "", 36), WIRE_CODE_NOT_FOUND, 36, 0); }
H(w_open_traversal) { post_welcome(sv, OP, B, open_bytes(B, "../ann", 6, "", 37), WIRE_CODE_INVALID_VALUE, 37, 0); }
H(w_open_dotdot) { post_welcome(sv, OP, B, open_bytes(B, "..", 2, "", 38), WIRE_CODE_NOT_FOUND, 38, 0); }
H(w_open_name_64)
{
    char n[64];
    memset(n, 'a', 64);
    post_welcome(sv, OP, B, open_bytes(B, n, 64, "", 39), WIRE_CODE_INVALID_VALUE, 39, 0);
}
H(w_open_name_with_nul) { post_welcome(sv, OP, B, open_bytes(B, "ann\0x", 5, "", 40), WIRE_CODE_INVALID_VALUE, 40, 0); }
H(w_open_bad_instance) { post_welcome(sv, OP, B, open_bytes(B, "ann", 3, "a/b", 41), WIRE_CODE_INVALID_VALUE, 41, 0); }

static size_t u32_msg(uint8_t *out, uint16_t type, uint32_t v, uint32_t id)
{
    put32(out + 12, v);
    return frame_msg(out, type, 0, id, 4);
}

H(w_close_handle_zero) { post_welcome(sv, OP, B, u32_msg(B, WIRE_CLOSE, 0, 42), WIRE_CODE_NOT_FOUND, 42, 0); }

H(w_close_twice)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    uint32_t h = do_open(&c, "ann", "");
    send_raw(&c, B, u32_msg(B, WIRE_CLOSE, h, 43));
    EXPECT_REPLY(&c, WIRE_OK, 43);
    expect_answer(&c, B, u32_msg(B, WIRE_CLOSE, h, 44), WIRE_CODE_NOT_FOUND, 44, 0);
    cl_close(&c);
}

/* SET_STATE with n entries of (name, weight). */
static size_t state_bytes(uint8_t *out, uint32_t handle, float g, int n, const char *const *names, const float *w,
                          uint32_t id)
{
    uint8_t *p = out + 12;
    p += put32(p, handle);
    p += put32(p, 1);
    p += putf(p, g);
    p += put16(p, (uint16_t)n);
    for (int i = 0; i < n; i++) {
        p += putcstr(p, names[i]);
        p += putf(p, w[i]);
    }
    return frame_msg(out, WIRE_SET_STATE, WIRE_FLAG_ACK, id, (size_t)(p - out - 12));
}

static void state_case(server *sv, const char *tok, int real_handle, float g, int n, const char *const *names,
                       const float *w, int code)
{
    client c;
    login(&c, sv->port, tok, tok[0] == 'v' ? WIRE_ROLE_VIEWER : WIRE_ROLE_OPERATOR);
    uint32_t h = real_handle ? do_open(&c, "ann", "") : 999;
    expect_answer(&c, B, state_bytes(B, h, g, n, names, w, 50), code, 50, 0);
    cl_close(&c);
}

static const char *const ANGER[] = { "anger", "fear", "anger" };

H(w_state_unknown_handle) { float w[] = { 0.5f }; state_case(sv, OP, 0, 1, 1, ANGER, w, WIRE_CODE_NOT_FOUND); }
H(w_state_nan_weight) { float w[] = { NAN }; state_case(sv, OP, 1, 1, 1, ANGER, w, WIRE_CODE_INVALID_VALUE); }
H(w_state_inf_scale) { float w[] = { 0.5f }; state_case(sv, OP, 1, INFINITY, 1, ANGER, w, WIRE_CODE_INVALID_VALUE); }
H(w_state_negative_weight) { float w[] = { -0.1f }; state_case(sv, OP, 1, 1, 1, ANGER, w, WIRE_CODE_INVALID_VALUE); }
H(w_state_weight_above_one) { float w[] = { 1.5f }; state_case(sv, OP, 1, 1, 1, ANGER, w, WIRE_CODE_INVALID_VALUE); }
H(w_state_duplicate_basis)
{
    static const char *const dup[] = { "anger", "anger" };
    float w[] = { 0.1f, 0.2f };
    state_case(sv, OP, 1, 1, 2, dup, w, WIRE_CODE_INVALID_VALUE);
}
H(w_state_unknown_basis)
{
    static const char *const nb[] = { "joy" };
    float w[] = { 0.1f };
    state_case(sv, OP, 1, 1, 1, nb, w, WIRE_CODE_NOT_FOUND);
}
H(w_state_bad_basis_name)
{
    static const char *const nb[] = { "Anger!" };
    float w[] = { 0.1f };
    state_case(sv, OP, 1, 1, 1, nb, w, WIRE_CODE_INVALID_VALUE);
}
H(w_state_as_viewer) { float w[] = { 0.5f }; state_case(sv, VIEWER, 1, 1, 1, ANGER, w, WIRE_CODE_FORBIDDEN); }

static void many_entries(server *sv, int real, int n, int code)
{
    static const char *names[1000];
    static float w[1000];
    for (int i = 0; i < n; i++) { names[i] = "anger"; w[i] = 0.5f; }
    state_case(sv, OP, real, 1, n, names, w, code);
}
H(w_state_65_entries) { many_entries(sv, 1, 65, WIRE_CODE_LIMIT); }
H(w_state_1000_entries_unknown_handle) { many_entries(sv, 0, 1000, WIRE_CODE_NOT_FOUND); }

H(w_state_list_overruns_payload)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    uint32_t h = do_open(&c, "ann", "");
    float w[] = { 0.5f };
    size_t n = state_bytes(B, h, 1, 1, ANGER, w, 51);
    put16(B + 12 + 12, 3); /* three entries announced, one present */
    expect_answer(&c, B, n, WIRE_CODE_MALFORMED, 51, 1);
    cl_close(&c);
}

static void sub_case(server *sv, const char *subj, int content, int enc, int w, int h, int q, int code)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    uint32_t hd = subj ? do_open(&c, subj, "") : 777;
    uint32_t id = subscribe_req(&c, hd, content, enc, w, h, 0, q);
    EXPECT_ERROR(&c, code, id);
    ping_ok(&c);
    cl_close(&c);
}

H(w_sub_unknown_handle) { sub_case(sv, NULL, 1, WIRE_ENC_F32, 0, 0, 0, WIRE_CODE_NOT_FOUND); }
H(w_sub_hemoglobin_jpeg) { sub_case(sv, "ann", 1, WIRE_ENC_JPEG, 0, 0, 0, WIRE_CODE_UNSUPPORTED); }
H(w_sub_unknown_content) { sub_case(sv, "ann", 9, WIRE_ENC_F32, 0, 0, 0, WIRE_CODE_UNSUPPORTED); }
H(w_sub_unknown_encoding) { sub_case(sv, "ann", 1, 77, 0, 0, 0, WIRE_CODE_UNSUPPORTED); }
H(w_sub_too_wide) { sub_case(sv, "ann", 1, WIRE_ENC_F32, 5000, 10, 0, WIRE_CODE_LIMIT); }
H(w_sub_too_tall) { sub_case(sv, "ann", 1, WIRE_ENC_F32, 10, 65535, 0, WIRE_CODE_LIMIT); }
H(w_sub_quality_101) { sub_case(sv, "ann", 2, WIRE_ENC_JPEG, 0, 0, 101, WIRE_CODE_INVALID_VALUE); }
H(w_sub_albedo_without_melanin) { sub_case(sv, "bo", 2, WIRE_ENC_F32, 0, 0, 0, WIRE_CODE_UNSUPPORTED); }

H(w_sub_over_stream_limit)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    uint32_t h = do_open(&c, "ann", "");
    for (int i = 0; i < 16; i++) subscribe(&c, h, 1, WIRE_ENC_F32, 8 + i, 8, 1);
    uint32_t id = subscribe_req(&c, h, 1, WIRE_ENC_F32, 8, 8, 1, 0);
    EXPECT_ERROR(&c, WIRE_CODE_LIMIT, id);
    ping_ok(&c);
    cl_close(&c);
}

H(w_unsubscribe_unknown) { post_welcome(sv, VIEWER, B, u32_msg(B, WIRE_UNSUBSCRIBE, 5, 52), WIRE_CODE_NOT_FOUND, 52, 0); }

H(w_open_over_handle_limit)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    for (int i = 0; i < 64; i++) do_open(&c, "bo", "");
    expect_answer(&c, B, open_bytes(B, "bo", 2, "", 53), WIRE_CODE_LIMIT, 53, 0);
    cl_close(&c);
}

static size_t ping_bytes(uint8_t *out, uint32_t id, uint16_t flags)
{
    put32(out + 12, id);
    put32(out + 16, 0);
    return frame_msg(out, WIRE_PING, flags, id, 8);
}

H(w_unknown_flags_ignored)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    send_raw(&c, B, ping_bytes(B, 54, 0xfffe));
    EXPECT_REPLY(&c, WIRE_PONG, 54);
    cl_close(&c);
}

H(w_ping_flood_in_order)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    enum { N = 20000 };
    size_t n = 0;
    uint8_t *buf = malloc((size_t)N * 20);
    for (uint32_t i = 1; i <= N; i++) n += ping_bytes(buf + n, i, 0);
    /* Sent from a thread of our own would be tidier; a child writes
     * instead, so the server's backpressure cannot deadlock us. */
    pid_t w = fork();
    if (w == 0) { send_raw(&c, buf, n); _exit(0); }
    for (uint32_t i = 1; i <= N; i++) EXPECT_REPLY(&c, WIRE_PONG, i);
    waitpid(w, NULL, 0);
    free(buf);
    cl_close(&c);
}

H(w_pipeline_without_reading)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    int flags = fcntl(c.fd, F_GETFL);
    fcntl(c.fd, F_SETFL, flags | O_NONBLOCK);
    size_t n = 0;
    for (uint32_t i = 1; i <= 50000; i++) n += ping_bytes(B + n, i, 0);
    size_t off = 0;
    long rss0 = rss_kb(sv->pid);
    double t0 = test_now_ms();
    /* The server stops reading once its replies back up: our writes stall
     * instead of its memory growing. */
    while (off < n && test_now_ms() - t0 < 1500) {
        ssize_t k = send(c.fd, B + off, n - off, MSG_NOSIGNAL);
        if (k > 0) off += (size_t)k;
        else usleep(10000);
    }
    long rss = rss_kb(sv->pid);
    printf("    pipelined %zu of %zu bytes unread; server RSS %ld -> %ld KiB\n", off, n, rss0, rss);
    /* Growth, not the total: the total moves with what blushd holds at
     * start (the render assets, the sanitizer's shadow memory), which is
     * not this case's subject. 1 MB of pings must not cost 64 MiB. */
    ASSERT_LT(rss - rss0, 64 * 1024);
    reset_close(&c);
}

H(w_bye_then_ping)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    size_t n = frame_msg(B, WIRE_BYE, 0, 55, 0);
    n += ping_bytes(B + n, 56, 0);
    send_raw(&c, B, n);
    int r = cl_reply(&c, 3000);
    ASSERT_EQ_INT(r, -1); /* closed, and no PONG first */
    cl_close(&c);
}

H(w_reset_mid_message)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    uint32_t h = do_open(&c, "ann", "");
    float w[] = { 0.5f };
    size_t n = state_bytes(B, h, 1, 1, ANGER, w, 57);
    send_raw(&c, B, n - 3);
    usleep(20000);
    reset_close(&c);
}

/* An operator and a viewer on one shared instance "stage", the viewer
 * subscribed to hemoglobin at side x side and 60 fps: returns the viewer's
 * stream and the operator's handle in *ho. */
static uint32_t stage(server *sv, client *op, client *v, int side, uint32_t *ho)
{
    login(op, sv->port, OP, WIRE_ROLE_OPERATOR);
    login(v, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    *ho = do_open(op, "ann", "stage");
    uint32_t hv = do_open(v, "ann", "stage");
    return subscribe(v, hv, 1, WIRE_ENC_F32, side, side, 60);
}

H(w_reset_while_streaming)
{
    client op, v;
    uint32_t ho;
    stage(sv, &op, &v, 1024, &ho);
    static const char *a[] = { "anger" };
    for (int i = 0; i < 30; i++) {
        float w[] = { (float)(i % 10) / 10.0f };
        send_state(&op, ho, (uint32_t)i + 1, 1.0f, 1, a, w, 0);
        usleep(5000);
    }
    reset_close(&v);
    ping_ok(&op);
    cl_close(&op);
}

H(w_stalled_reader)
{
    client op, v;
    uint32_t ho;
    uint32_t s = stage(sv, &op, &v, 512, &ho);
    long r0 = rss_kb(sv->pid);
    static const char *a[] = { "anger" };
    for (int i = 0; i < 100; i++) {
        float w[] = { (float)(i % 50) / 50.0f + 0.01f };
        send_state(&op, ho, (uint32_t)i + 1, 1.0f, 1, a, w, 0);
        usleep(10000);
    }
    ping_ok(&op); /* the operator is never slowed by the stalled viewer */
    long r1 = rss_kb(sv->pid);
    printf("    stalled viewer: RSS %ld -> %ld KiB over 100 states of 1 MiB frames\n", r0, r1);
    ASSERT_LT(r1 - r0, 48 * 1024);
    /* Reading again, the viewer soon sees the latest state. */
    frame f;
    uint32_t seq = 0;
    for (int i = 0; i < 20 && seq != 100; i++) {
        EXPECT_FRAME(&v, s, &f, 5000);
        seq = f.f.state_seq;
        free(f.data);
    }
    ASSERT_EQ_INT(seq, 100);
    cl_close(&v);
    cl_close(&op);
}

H(w_split_at_every_offset)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    uint32_t h = do_open(&c, "ann", "");
    float w[] = { 0.25f };
    for (uint32_t k = 1; k < 40; k++) {
        size_t n = state_bytes(B, h, 1, 1, ANGER, w, 100 + k);
        size_t cut = k % n;
        send_raw(&c, B, cut);
        usleep(1000);
        send_raw(&c, B + cut, n - cut);
        EXPECT_REPLY(&c, WIRE_OK, 100 + k);
    }
    cl_close(&c);
}

H(w_messages_byte_by_byte)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    size_t n = 0;
    for (uint32_t i = 1; i <= 10; i++) n += ping_bytes(B + n, i, 0);
    for (size_t i = 0; i < n; i++) send_raw(&c, B + i, 1);
    for (uint32_t i = 1; i <= 10; i++) EXPECT_REPLY(&c, WIRE_PONG, i);
    cl_close(&c);
}

/* ------------------------------------------------------------------ */
/* Uploads                                                             */

static size_t upload_bytes(uint8_t *out, const char *name, const char *src, int w, int h, int npix, float fill,
                           uint32_t id)
{
    uint8_t *p = out + 12;
    p += putcstr(p, name);
    p += putcstr(p, src);
    p += put16(p, (uint16_t)w);
    p += put16(p, (uint16_t)h);
    for (int i = 0; i < npix; i++) p += putf(p, fill + 0.0001f * (float)(i % 37));
    return frame_msg(out, WIRE_UPLOAD_NEUTRAL, 0, id, (size_t)(p - out - 12));
}

static int listed(server *sv, const char *name)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    int found = subject_listed(&c, name);
    cl_close(&c);
    return found;
}

H(u_upload_as_viewer)
{
    post_welcome(sv, VIEWER, B, upload_bytes(B, "carl", "ann", 32, 24, 32 * 24, 0.05f, 60), WIRE_CODE_FORBIDDEN, 60, 0);
}
H(u_size_mismatch)
{
    post_welcome(sv, OP, B, upload_bytes(B, "carl", "ann", 16, 16, 256, 0.05f, 61), WIRE_CODE_INVALID_VALUE, 61, 0);
}
H(u_unknown_source)
{
    post_welcome(sv, OP, B, upload_bytes(B, "carl", "zoe", 32, 24, 32 * 24, 0.05f, 62), WIRE_CODE_NOT_FOUND, 62, 0);
}
H(u_traversal_name)
{
    post_welcome(sv, OP, B, upload_bytes(B, "../evil", "ann", 32, 24, 32 * 24, 0.05f, 63), WIRE_CODE_INVALID_VALUE, 63, 0);
    char p[800];
    snprintf(p, sizeof p, "%s/../evil.exr", subjects_dir);
    ASSERT(access(p, F_OK) != 0);
}
H(u_dot_names)
{
    const char *names[] = { ".", "..", ".hidden", ".x.exr.up.1.2" };
    for (int i = 0; i < 4; i++)
        post_welcome(sv, OP, B, upload_bytes(B, names[i], "ann", 32, 24, 32 * 24, 0.05f, 64), WIRE_CODE_INVALID_VALUE,
                     64, 0);
    ASSERT(!listed(sv, "."));
}
H(u_nan_pixel)
{
    size_t n = upload_bytes(B, "carl", "ann", 32, 24, 32 * 24, 0.05f, 65);
    putf(B + n - 4 * 10, NAN);
    post_welcome(sv, OP, B, n, WIRE_CODE_INVALID_VALUE, 65, 0);
    ASSERT(!listed(sv, "carl"));
}
H(u_negative_pixels)
{
    post_welcome(sv, OP, B, upload_bytes(B, "carl", "ann", 32, 24, 32 * 24, -5.0f, 66), WIRE_CODE_INVALID_VALUE, 66, 0);
}
H(u_truncated_pixels)
{
    post_welcome(sv, OP, B, upload_bytes(B, "carl", "ann", 32, 24, 32 * 24 - 1, 0.05f, 67), WIRE_CODE_MALFORMED, 67, 1);
    ASSERT(!listed(sv, "carl"));
}
H(u_disconnect_midway)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    size_t n = upload_bytes(B, "carl", "ann", 32, 24, 32 * 24, 0.05f, 68);
    send_raw(&c, B, n / 2);
    usleep(50000);
    reset_close(&c);
    usleep(100000);
    ASSERT(!listed(sv, "carl"));
    char cmd[800], out[4096];
    snprintf(cmd, sizeof cmd, "ls -A %s", subjects_dir);
    test_run_cmd(cmd, out, sizeof out);
    ASSERT(!strstr(out, "carl"));
}
H(u_name_like_temporary)
{
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
    send_raw(&c, B, upload_bytes(B, "take.exr.tmp.2", "ann", 32, 24, 32 * 24, 0.05f, 69));
    EXPECT_REPLY(&c, WIRE_OK, 69);
    cl_close(&c);
    kill(sv->pid, SIGHUP);
    ASSERT(wait_log(sv, "reloaded", 5000));
    ASSERT(listed(sv, "take.exr.tmp.2"));
}
H(u_sigkill_during_uploads)
{
    /* Ten uploads each cut short by kill -9 at a different moment; after
     * each restart the old subjects load and a new one is absent or whole. */
    for (int k = 0; k < 10; k++) {
        client c;
        login(&c, sv->port, OP, WIRE_ROLE_OPERATOR);
        char name[32];
        snprintf(name, sizeof name, "up%d", k);
        send_raw(&c, B, upload_bytes(B, name, "ann", 32, 24, 32 * 24, 0.05f, 70));
        usleep((useconds_t)(k * 3000));
        kill(sv->pid, SIGKILL);
        waitpid(sv->pid, NULL, 0);
        cl_close(&c);
        start_battery(sv);
        ASSERT(listed(sv, "ann"));
        ASSERT(listed(sv, "bo"));
        char path[800];
        snprintf(path, sizeof path, "%s/%s.exr", subjects_dir, name);
        if (access(path, F_OK) == 0) {
            rig_subject *s = NULL;
            rig_error err;
            ASSERT_OK(rig_subject_read(path, &s, &err));
            rig_subject_free(s);
        }
    }
}

/* ------------------------------------------------------------------ */
/* HTTP: --metrics and --http                                          */

static char body[1 << 17];

static int req(int port, const char *r) { return http_exchange(port, r, body, sizeof body, 3000); }

H(x_metrics_unknown_path) { ASSERT_EQ_INT(req(sv->mport, "GET /nope HTTP/1.1\r\n\r\n"), 404); }
H(x_metrics_post) { ASSERT_EQ_INT(req(sv->mport, "POST /metrics HTTP/1.1\r\nContent-Length: 5\r\n\r\nhello"), 404); }
H(x_metrics_head_too_large)
{
    char *r = malloc(6000);
    memcpy(r, "GET /metrics HTTP/1.1\r\nX: ", 26);
    memset(r + 26, 'a', 5000);
    r[5026] = 0;
    ASSERT_EQ_INT(req(sv->mport, r), 431);
    free(r);
}
H(x_metrics_nul_byte)
{
    client c;
    cl_connect(&c, sv->mport);
    send_raw(&c, "GET /metrics\0 HTTP/1.1\r\n\r\n", 26);
    char b[512];
    cl_read_all(&c, b, sizeof b, 2000);
    ASSERT_STR_CONTAINS(b, "400 Bad Request");
    cl_close(&c);
}
H(x_metrics_slowloris)
{
    client c;
    cl_connect(&c, sv->mport);
    send_raw(&c, "GET /met", 8);
    double t0 = test_now_ms();
    char b[64];
    EXPECT_READABLE(c.fd, 3000);
    ASSERT_LE(recv(c.fd, b, sizeof b, 0), 0); /* closed, nothing said */
    ASSERT_LT(test_now_ms() - t0, 2000);
    cl_close(&c);
}
H(x_metrics_idle_flood)
{
    /* Twelve, not more: the listener's backlog is 16, and a SYN the kernel
     * drops comes back a second later, past --metrics-timeout. */
    int fds[12];
    for (int i = 0; i < 12; i++) { fds[i] = open_nonblocking(sv->mport); usleep(2000); }
    usleep(50000);
    int code = healthz(sv->mport);
    /* Eight idle peers fill the cap: the oldest of them gives way, and the
     * probe is answered (a flood must not fail a liveness probe). */
    ASSERT_EQ_INT(code, 200);
    ASSERT(log_contains(sv, "closed the oldest idle one"));
    for (int i = 0; i < 12; i++) close(fds[i]);
}
H(x_metrics_idle_expire)
{
    int fds[8];
    for (int i = 0; i < 8; i++) fds[i] = open_nonblocking(sv->mport);
    usleep(900000); /* past --metrics-timeout 600 */
    ASSERT_EQ_INT(healthz(sv->mport), 200);
    for (int i = 0; i < 8; i++) close(fds[i]);
}
H(x_metrics_never_reads)
{
    int fds[6];
    for (int i = 0; i < 6; i++) {
        fds[i] = open_nonblocking(sv->mport);
        usleep(2000);
        send(fds[i], "GET /metrics HTTP/1.1\r\n\r\n", 25, MSG_NOSIGNAL);
    }
    usleep(50000);
    ASSERT(metric(sv, "blush_metrics_connections") >= 1);
    for (int i = 0; i < 6; i++) close(fds[i]);
}
H(x_metrics_reports_bounds)
{
    ASSERT_EQ_INT(metric(sv, "blush_product_cache_bytes"), 0);
    ASSERT_EQ_INT(metric(sv, "blush_product_cache_limit_bytes"), 256 << 20);
    ASSERT_EQ_INT(metric(sv, "blush_streams"), 0);
    ASSERT_EQ_INT(metric(sv, "blush_output_queued_bytes"), 0);
    ASSERT_EQ_INT(metric(sv, "blush_jobs_inflight"), 0);
}

static void http_4xx(int port, const char *r)
{
    int code = req(port, r);
    ASSERT_GE(code, 400);
    ASSERT_LT(code, 500);
    ASSERT(!strstr(body, "root:"));
}

H(x_http_traversal) { http_4xx(sv->hport, "GET /../../../../etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n"); }
H(x_http_encoded_traversal) { http_4xx(sv->hport, "GET /%2e%2e/%2e%2e/etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n"); }
H(x_http_absolute_path) { http_4xx(sv->hport, "GET //etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n"); }
H(x_http_method_junk) { http_4xx(sv->hport, "BREW /coffee HTTP/1.1\r\nHost: x\r\n\r\n"); }
H(x_http_head_too_large)
{
    char *r = malloc(10000);
    memcpy(r, "GET / HTTP/1.1\r\nX: ", 19);
    memset(r + 19, 'b', 9000);
    memcpy(r + 9019, "\r\n\r\n", 5);
    http_4xx(sv->hport, r);
    free(r);
}
H(x_http_ws_without_upgrade) { http_4xx(sv->hport, "GET /ws HTTP/1.1\r\nHost: x\r\n\r\n"); }
H(x_http_ws_bad_version)
{
    http_4xx(sv->hport, "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 12\r\n\r\n");
}
H(x_http_ws_no_key)
{
    http_4xx(sv->hport, "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                        "Sec-WebSocket-Version: 13\r\n\r\n");
}
H(x_http_index_served) { ASSERT_EQ_INT(req(sv->hport, "GET / HTTP/1.1\r\nHost: x\r\n\r\n"), 200); }
H(x_http_slowloris)
{
    client c;
    cl_connect(&c, sv->hport);
    send_raw(&c, "GET / HT", 8);
    char b[64];
    EXPECT_READABLE(c.fd, 3000);
    ASSERT_LE(recv(c.fd, b, sizeof b, 0), 0);
    cl_close(&c);
}
H(x_http_connection_flood)
{
    raise_nofile(4096);
    static int fds[100];
    for (int i = 0; i < 100; i++) fds[i] = open_nonblocking(sv->hport);
    /* Over --max-connections: a protocol client is refused with LIMIT bytes
     * (tried until the flood has been accepted; it is closed again by the
     * 600 ms handshake timeout, so no fixed sleep). */
    int r = 0;
    for (int i = 0; i < 50 && r != -WIRE_CODE_LIMIT; i++) {
        client c;
        r = hello_as(&c, sv->port, OP);
        cl_close(&c);
        if (r != -WIRE_CODE_LIMIT) usleep(10000);
    }
    ASSERT_EQ_INT(r, -WIRE_CODE_LIMIT);
    for (int i = 0; i < 100; i++) close(fds[i]);
}

/* A WebSocket client: the upgrade, then masked frames. */
static int ws_connect(int port)
{
    client c;
    cl_connect(&c, port);
    const char *up = "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                     "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";
    send_raw(&c, up, strlen(up));
    char b[1024];
    size_t n = 0;
    while (n < sizeof b - 1 && !strstr(b, "\r\n\r\n")) {
        EXPECT_READABLE(c.fd, 3000);
        ssize_t k = recv(c.fd, b + n, 1, 0);
        ASSERT_EQ_INT(k, 1);
        n++;
        b[n] = 0;
    }
    ASSERT_STR_CONTAINS(b, "101");
    int fd = c.fd;
    free(c.buf);
    return fd;
}

static void ws_send_frame(int fd, int op, int fin, const uint8_t *p, uint64_t n, int masked, uint64_t declared)
{
    uint8_t head[WS_HEAD_MAX];
    uint8_t mask[4] = { 1, 2, 3, 4 };
    size_t hl = ws_frame_head_write(head, op, fin, declared ? declared : n, masked ? mask : NULL);
    client c = { .fd = fd };
    send_raw(&c, head, hl);
    uint8_t *m = malloc(n + 1);
    for (uint64_t i = 0; i < n; i++) m[i] = masked ? (uint8_t)(p[i] ^ mask[i % 4]) : p[i];
    if (n) send_raw(&c, m, n);
    free(m);
}

/* Reads until the server closes; returns the close code it sent (0: none). */
static int ws_until_close(int fd)
{
    uint8_t b[4096];
    size_t n = 0;
    int code = 0;
    for (;;) {
        struct pollfd p = { fd, POLLIN, 0 };
        if (poll(&p, 1, 3000) <= 0) break;
        ssize_t k = recv(fd, b + n, sizeof b - n, 0);
        if (k <= 0) break;
        n += (size_t)k;
        /* A close frame from the server: 0x88, length, code. */
        for (size_t i = 0; i + 4 <= n; i++)
            if (b[i] == 0x88 && b[i + 1] >= 2 && b[i + 1] <= 125) { code = b[i + 2] << 8 | b[i + 3]; break; }
        if (n == sizeof b) n = 0;
    }
    return code;
}

H(x_ws_unmasked_frame)
{
    int fd = ws_connect(sv->hport);
    uint8_t p[12] = { 0 };
    ws_send_frame(fd, WS_OP_BINARY, 1, p, sizeof p, 0, 0);
    ASSERT_EQ_INT(ws_until_close(fd), WS_CLOSE_PROTOCOL);
    close(fd);
}
H(x_ws_text_frame)
{
    int fd = ws_connect(sv->hport);
    ws_send_frame(fd, WS_OP_TEXT, 1, (const uint8_t *)"hello", 5, 1, 0);
    ASSERT_NE_INT(ws_until_close(fd), 0);
    close(fd);
}
H(x_ws_huge_length)
{
    int fd = ws_connect(sv->hport);
    ws_send_frame(fd, WS_OP_BINARY, 1, NULL, 0, 1, (uint64_t)1 << 62);
    ASSERT_NE_INT(ws_until_close(fd), 0);
    close(fd);
}
H(x_ws_oversize_ping)
{
    int fd = ws_connect(sv->hport);
    static uint8_t p[126];
    ws_send_frame(fd, WS_OP_PING, 1, p, sizeof p, 1, 0);
    ASSERT_EQ_INT(ws_until_close(fd), WS_CLOSE_PROTOCOL);
    close(fd);
}
H(x_ws_garbage_v1)
{
    int fd = ws_connect(sv->hport);
    size_t n = frame_msg(B, WIRE_PING, 0, 80, 0);
    ws_send_frame(fd, WS_OP_BINARY, 1, B, n, 1, 0);
    ASSERT_NE_INT(ws_until_close(fd), 0);
    close(fd);
}
H(x_ws_fragmented_hello)
{
    int fd = ws_connect(sv->hport);
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 81);
    ws_send_frame(fd, WS_OP_BINARY, 0, B, 5, 1, 0);
    ws_send_frame(fd, WS_OP_CONT, 0, B + 5, 9, 1, 0);
    ws_send_frame(fd, WS_OP_CONT, 1, B + 14, n - 14, 1, 0);
    uint8_t b[256];
    EXPECT_READABLE(fd, 3000);
    ssize_t k = recv(fd, b, sizeof b, 0);
    ASSERT_GT(k, 2 + 12);
    ASSERT_EQ_INT(b[0], 0x82);
    ASSERT_EQ_INT(b[2 + 4], WIRE_WELCOME);
    close(fd);
}
H(x_ws_close_mid_message)
{
    int fd = ws_connect(sv->hport);
    size_t n = hello_bytes(B, "BLSH", 1, OP, strlen(OP), 82);
    ws_send_frame(fd, WS_OP_BINARY, 0, B, n / 2, 1, 0);
    struct linger l = { 1, 0 };
    setsockopt(fd, SOL_SOCKET, SO_LINGER, &l, sizeof l);
    close(fd);
}

/* ------------------------------------------------------------------ */
/* Start-up files                                                      */

H(s_tokens_missing)
{
    EXPECT_BLUSHD_EXIT(1, "/nonexistent/tokens", "--tokens /nonexistent/tokens");
    (void)sv;
}
H(s_tokens_nul) { static const char t[] = "admin ab\0cdef-long-secret\n"; expect_tokens_refused(t, sizeof t - 1, ":1:"); (void)sv; }
H(s_tokens_escape) { static const char t[] = "viewer good-token-1\nviewer bad\x1b[31mtoken\n"; expect_tokens_refused(t, sizeof t - 1, ":2:"); (void)sv; }
H(s_tokens_del_byte) { static const char t[] = "viewer tok\x7f" "enenenen\n"; expect_tokens_refused(t, sizeof t - 1, ":1:"); (void)sv; }
H(s_tokens_short) { static const char t[] = "viewer abc\n"; expect_tokens_refused(t, sizeof t - 1, ":1:"); (void)sv; }
H(s_tokens_bad_role) { static const char t[] = "root some-long-token\n"; expect_tokens_refused(t, sizeof t - 1, ":1:"); (void)sv; }
H(s_tokens_long_line)
{
    static char t[2100];
    memcpy(t, "viewer ", 7);
    memset(t + 7, 'x', 2000);
    t[2007] = '\n';
    expect_tokens_refused(t, 2008, ":1:");
    (void)sv;
}
H(s_tokens_binary)
{
    static uint8_t t[512];
    for (int i = 0; i < 512; i++) t[i] = (uint8_t)(i * 37 + 11);
    expect_tokens_refused(t, sizeof t, ""); /* the file named, whatever its line */
    (void)sv;
}
H(s_tokens_crlf_accepted)
{
    static const char t[] = "operator " OP " desk\r\nviewer " VIEWER "\r\n";
    test_write_file(tokens_path, t, sizeof t - 1);
    kill(sv->pid, SIGHUP); /* a reload with CRLF lines keeps working */
    ASSERT(wait_log(sv, "reloaded 2 tokens", 5000));
}
H(s_tokens_reload_bad_kept_old)
{
    static const char t[] = "operator ab\0cdefgh-long\n";
    test_write_file(tokens_path, t, sizeof t - 1);
    kill(sv->pid, SIGHUP);
    ASSERT(wait_log(sv, "tokens not reloaded", 5000));
    client c;
    login(&c, sv->port, OP, WIRE_ROLE_OPERATOR); /* the old tokens still hold */
    cl_close(&c);
    int r = hello_as(&c, sv->port, "ab");
    ASSERT_EQ_INT(r, -WIRE_CODE_AUTH);
    cl_close(&c);
}
H(s_subjects_missing)
{
    EXPECT_BLUSHD_EXIT_RAW(1, "/nonexistent/dir", "--subjects /nonexistent/dir --listen 127.0.0.1:0");
    (void)sv;
}

static void reload_skips(server *sv, const char *file, const void *p, size_t n, const char *name)
{
    char path[800];
    snprintf(path, sizeof path, "%s/%s", subjects_dir, file);
    if (p) test_write_file(path, p, n);
    kill(sv->pid, SIGHUP);
    /* A wait, not a timing check: under ASan on a loaded machine the
     * reload job can take several seconds. */
    ASSERT(wait_log(sv, "reloaded 2 subjects", 20000));
    ASSERT(!listed(sv, name));
    ASSERT(listed(sv, "ann"));
    unlink(path);
}

H(s_garbage_subject) { reload_skips(sv, "junk.exr", "not an exr at all", 17, "junk"); }
H(s_truncated_subject)
{
    char src[800], *buf = malloc(1 << 20);
    snprintf(src, sizeof src, "%s/ann.exr", subjects_dir);
    FILE *f = fopen(src, "rb");
    size_t n = fread(buf, 1, 1 << 20, f);
    fclose(f);
    reload_skips(sv, "half.exr", buf, n / 2, "half");
    free(buf);
}
H(s_symlink_subject)
{
    char path[800];
    snprintf(path, sizeof path, "%s/passwd.exr", subjects_dir);
    ASSERT_EQ_INT(symlink("/etc/passwd", path), 0);
    reload_skips(sv, "passwd.exr", NULL, 0, "passwd");
}
H(s_hidden_subject)
{
    char src[800], *buf = malloc(1 << 20);
    snprintf(src, sizeof src, "%s/ann.exr", subjects_dir);
    FILE *f = fopen(src, "rb");
    size_t n = fread(buf, 1, 1 << 20, f);
    fclose(f);
    reload_skips(sv, ".ghost.exr", buf, n, ".ghost");
    free(buf);
}
H(s_folder_named_exr)
{
    char path[800];
    snprintf(path, sizeof path, "%s/dir.exr", subjects_dir);
    ASSERT_EQ_INT(mkdir(path, 0755), 0);
    reload_skips(sv, "dir.exr", NULL, 0, "dir");
    rmdir(path);
}
H(s_public_listen_without_tokens)
{
    EXPECT_BLUSHD_EXIT_RAW(2, NULL, "--subjects %s --listen 0.0.0.0:0", subjects_dir);
    (void)sv;
}
H(s_bad_limit_values)
{
    const char *bad[] = { "--max-fps 0", "--product-cache 0", "--fd-reserve 1", "--metrics-timeout -5",
                          "--max-connections 1e9", "--shutdown-drain x" };
    for (int i = 0; i < 6; i++) EXPECT_BLUSHD_EXIT(2, NULL, "%s", bad[i]);
    (void)sv;
}
H(s_bad_metrics_address)
{
    /* Refused before the protocol listener says "listening". */
    EXPECT_BLUSHD_REFUSED("--metrics nowhere: expected HOST:PORT", "--metrics nowhere");
    EXPECT_BLUSHD_REFUSED("--http nowhere: expected HOST:PORT", "--http nowhere");
    (void)sv;
}

/* ------------------------------------------------------------------ */
/* Connections and resources                                           */

H(e_connection_flood)
{
    static client cs[100];
    int ok = 0, limit = 0;
    for (int i = 0; i < 100; i++) {
        int r = hello_as(&cs[i], sv->port, VIEWER);
        if (r == WIRE_ROLE_VIEWER) ok++;
        else if (r == -WIRE_CODE_LIMIT) limit++;
    }
    printf("    100 connections: %d welcomed, %d LIMIT\n", ok, limit);
    ASSERT_EQ_INT(ok + limit, 100); /* every refusal is an ERROR, none a reset */
    ASSERT_GT(limit, 0);
    for (int i = 0; i < 100; i++) cl_close(&cs[i]);
}
H(e_handshake_flood)
{
    int fds[50];
    for (int i = 0; i < 50; i++) fds[i] = open_nonblocking(sv->port);
    usleep(1000000); /* past the 600 ms handshake timeout: all closed */
    ASSERT_EQ_INT(metric(sv, "blush_connections"), 0);
    for (int i = 0; i < 50; i++) close(fds[i]);
}
H(e_handle_churn)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    for (int i = 0; i < 300; i++) {
        uint32_t h = do_open(&c, i % 2 ? "ann" : "bo", i % 3 ? "" : "shared");
        send_raw(&c, B, u32_msg(B, WIRE_CLOSE, h, 90));
        EXPECT_REPLY(&c, WIRE_OK, 90);
    }
    ASSERT_EQ_INT(metric(sv, "blush_shared_instances"), 0);
    cl_close(&c);
}
H(e_subscribe_churn)
{
    client c;
    login(&c, sv->port, VIEWER, WIRE_ROLE_VIEWER);
    uint32_t h = do_open(&c, "ann", "");
    unsigned seed = 17;
    long peak = 0;
    for (int i = 0; i < 40; i++) {
        seed = seed * 1103515245u + 12345u;
        int w = 256 + (int)(seed >> 16) % 768, hh = 256 + (int)(seed >> 8) % 768;
        uint32_t s = subscribe(&c, h, 1, WIRE_ENC_F32, w, hh, 60);
        frame f;
        EXPECT_FRAME(&c, s, &f, 10000);
        free(f.data);
        long cb = metric(sv, "blush_product_cache_bytes");
        if (cb > peak) peak = cb;
        send_raw(&c, B, u32_msg(B, WIRE_UNSUBSCRIBE, s, 91));
        EXPECT_REPLY(&c, WIRE_OK, 91);
    }
    printf("    product cache peak %ld bytes, now %ld\n", peak, metric(sv, "blush_product_cache_bytes"));
    ASSERT_LE(peak, 64 << 20);
    ASSERT_EQ_INT(metric(sv, "blush_product_cache_bytes"), 0);
    cl_close(&c);
}
H(e_many_slow_streams)
{
    static client cs[8];
    for (int i = 0; i < 8; i++) {
        login(&cs[i], sv->port, VIEWER, WIRE_ROLE_VIEWER);
        uint32_t h = do_open(&cs[i], "ann", "");
        for (int k = 0; k < 16; k++) subscribe(&cs[i], h, 1, WIRE_ENC_F32, 300 + k, 300, 60);
    }
    usleep(300000);
    long cb = metric(sv, "blush_product_cache_bytes");
    ASSERT_LE(cb, 256 << 20);
    for (int i = 0; i < 8; i++) reset_close(&cs[i]);
}
H(e_sigterm_under_load)
{
    static client cs[10];
    int idle = open_nonblocking(sv->mport);
    for (int i = 0; i < 10; i++) {
        login(&cs[i], sv->port, VIEWER, WIRE_ROLE_VIEWER);
        uint32_t h = do_open(&cs[i], "ann", "");
        subscribe(&cs[i], h, 1, WIRE_ENC_F32, 1024, 1024, 60);
    }
    kill(sv->pid, SIGTERM);
    ASSERT_EQ_INT(wait_exit(sv->pid, 4000), 0);
    for (int i = 0; i < 10; i++) cl_close(&cs[i]);
    close(idle);
    start_battery(sv); /* the runner checks a fresh server on the same folder */
}

/* ------------------------------------------------------------------ */

static const test_case cases[] = {
    TEST(t_h_first_message_ping), TEST(t_h_first_message_over_4096), TEST(t_h_bad_magic), TEST(t_h_major_2),
    TEST(t_h_wrong_token), TEST(t_h_empty_token), TEST(t_h_token_prefix), TEST(t_h_token_with_nul_tail),
    TEST(t_h_token_overruns_payload), TEST(t_h_empty_hello), TEST(t_h_unknown_type_first),
    TEST(t_h_http_on_v1_port), TEST(t_h_tls_client_hello), TEST(t_h_hello_byte_by_byte),
    TEST(t_h_slowloris_hello), TEST(t_h_silent_connection), TEST(t_h_pipelined_after_hello),
    TEST(t_h_failed_hello_discards_pipeline), TEST(t_h_hello_trailing_bytes), TEST(t_h_hello_exactly_4096),
    TEST(t_h_half_header_then_close), TEST(t_h_reset_mid_hello), TEST(t_h_second_hello),

    TEST(t_w_unknown_type), TEST(t_w_client_sends_frame), TEST(t_w_client_sends_error), TEST(t_w_payload_over_max),
    TEST(t_w_length_u32_max), TEST(t_w_garbage_ff), TEST(t_w_open_truncated_string), TEST(t_w_open_unknown_subject),
    TEST(t_w_open_traversal), TEST(t_w_open_dotdot), TEST(t_w_open_name_64), TEST(t_w_open_name_with_nul),
    TEST(t_w_open_bad_instance), TEST(t_w_close_handle_zero), TEST(t_w_close_twice),
    TEST(t_w_state_unknown_handle), TEST(t_w_state_nan_weight), TEST(t_w_state_inf_scale),
    TEST(t_w_state_negative_weight), TEST(t_w_state_weight_above_one), TEST(t_w_state_duplicate_basis),
    TEST(t_w_state_unknown_basis), TEST(t_w_state_bad_basis_name), TEST(t_w_state_as_viewer),
    TEST(t_w_state_65_entries), TEST(t_w_state_1000_entries_unknown_handle), TEST(t_w_state_list_overruns_payload),
    TEST(t_w_sub_unknown_handle), TEST(t_w_sub_hemoglobin_jpeg), TEST(t_w_sub_unknown_content),
    TEST(t_w_sub_unknown_encoding), TEST(t_w_sub_too_wide), TEST(t_w_sub_too_tall), TEST(t_w_sub_quality_101),
    TEST(t_w_sub_albedo_without_melanin), TEST(t_w_sub_over_stream_limit), TEST(t_w_unsubscribe_unknown),
    TEST(t_w_open_over_handle_limit), TEST(t_w_unknown_flags_ignored), TEST(t_w_ping_flood_in_order),
    TEST(t_w_pipeline_without_reading), TEST(t_w_bye_then_ping), TEST(t_w_reset_mid_message),
    TEST(t_w_reset_while_streaming), TEST(t_w_stalled_reader), TEST(t_w_split_at_every_offset),
    TEST(t_w_messages_byte_by_byte),

    TEST(t_u_upload_as_viewer), TEST(t_u_size_mismatch), TEST(t_u_unknown_source), TEST(t_u_traversal_name),
    TEST(t_u_dot_names), TEST(t_u_nan_pixel), TEST(t_u_negative_pixels), TEST(t_u_truncated_pixels),
    TEST(t_u_disconnect_midway), TEST(t_u_name_like_temporary), TEST(t_u_sigkill_during_uploads),

    TEST(t_x_metrics_unknown_path), TEST(t_x_metrics_post), TEST(t_x_metrics_head_too_large),
    TEST(t_x_metrics_nul_byte), TEST(t_x_metrics_slowloris), TEST(t_x_metrics_idle_flood),
    TEST(t_x_metrics_idle_expire), TEST(t_x_metrics_never_reads), TEST(t_x_metrics_reports_bounds),
    TEST(t_x_http_traversal), TEST(t_x_http_encoded_traversal), TEST(t_x_http_absolute_path),
    TEST(t_x_http_method_junk), TEST(t_x_http_head_too_large), TEST(t_x_http_ws_without_upgrade),
    TEST(t_x_http_ws_bad_version), TEST(t_x_http_ws_no_key), TEST(t_x_http_index_served), TEST(t_x_http_slowloris),
    TEST(t_x_http_connection_flood), TEST(t_x_ws_unmasked_frame), TEST(t_x_ws_text_frame), TEST(t_x_ws_huge_length),
    TEST(t_x_ws_oversize_ping), TEST(t_x_ws_garbage_v1), TEST(t_x_ws_fragmented_hello),
    TEST(t_x_ws_close_mid_message),

    TEST(t_s_tokens_missing), TEST(t_s_tokens_nul), TEST(t_s_tokens_escape), TEST(t_s_tokens_del_byte),
    TEST(t_s_tokens_short), TEST(t_s_tokens_bad_role), TEST(t_s_tokens_long_line), TEST(t_s_tokens_binary),
    TEST(t_s_tokens_crlf_accepted), TEST(t_s_tokens_reload_bad_kept_old), TEST(t_s_subjects_missing),
    TEST(t_s_garbage_subject), TEST(t_s_truncated_subject), TEST(t_s_symlink_subject), TEST(t_s_hidden_subject),
    TEST(t_s_folder_named_exr), TEST(t_s_public_listen_without_tokens), TEST(t_s_bad_limit_values),
    TEST(t_s_bad_metrics_address),

    TEST(t_e_connection_flood), TEST(t_e_handshake_flood), TEST(t_e_handle_churn), TEST(t_e_subscribe_churn),
    TEST(t_e_many_slow_streams), TEST(t_e_sigterm_under_load),
    { 0 },
};

int main(int argc, char **argv)
{
    signal(SIGPIPE, SIG_IGN);
    return test_main(cases, argc, argv);
}
