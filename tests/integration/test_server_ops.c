/* blushd as operations see it: a SIGHUP while a subject file is half
 * copied keeps the loaded subject, /healthz answers through a flood of
 * idle --metrics connections, /metrics follows the Prometheus conventions
 * (process_*, build info, counters of uploads, reloads, skipped subjects
 * and Live Link sources), Live Link start-up refuses and warns early, an
 * upload that does not look like skin is stored with a warning, and the
 * client's Live Link tools say plainly what went wrong. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "srvtest.h"

/* ------------------------------------------------------------------ */
/* Helpers                                                             */

static size_t file_bytes(const char *path, uint8_t **out)
{
    FILE *f = fopen(path, "rb");
    ASSERT(f);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    *out = malloc((size_t)n);
    ASSERT_EQ_INT(fread(*out, 1, (size_t)n, f), (size_t)n);
    fclose(f);
    return (size_t)n;
}

/* ------------------------------------------------------------------ */
/* Reload                                                              */

/* hero.exr half copied over a good one: the reload refuses the new file,
 * says so, keeps serving the loaded hero, and counts it; once the file is
 * whole the next reload takes it. A file that is gone still goes. */
static void test_reload_keeps_half_copied_subject(void)
{
    if (!subjects_dir[0]) make_subjects();
    make_subject(subjects_dir, "hero", 32, 24, 1);
    server sv;
    start_server_args(&sv, NULL, 1);
    client c;
    hello(&c, sv.port);
    ASSERT(subject_listed(&c, "hero"));
    char path[800];
    snprintf(path, sizeof path, "%s/hero.exr", subjects_dir);
    uint8_t *whole;
    size_t n = file_bytes(path, &whole);
    test_write_file(path, whole, n / 2); /* the copy in progress */
    kill(sv.pid, SIGHUP);
    ASSERT(wait_log(&sv, "reloaded", 10000));
    ASSERT(subject_listed(&c, "hero"));
    ASSERT(log_contains(&sv, "refused the new hero.exr"));
    ASSERT(log_contains(&sv, "still serving the loaded \"hero\""));
    uint32_t h = do_open(&c, "hero", "");
    uint32_t s = subscribe(&c, h, 1, WIRE_ENC_F32, 0, 0, 0);
    frame f;
    ASSERT_EQ_INT(next_frame(&c, s, &f, 5000), 1);
    ASSERT_EQ_INT(f.f.width, 32);
    free(f.data);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_subjects_kept_total"), 1);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_subjects_skipped_total"), 1);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_reloads_total{result=\"done\"}"), 1);
    /* The copy completes: the next reload reads it, nothing kept. */
    test_write_file(path, whole, n);
    free(whole);
    char bo[800];
    snprintf(bo, sizeof bo, "%s/bo.exr", subjects_dir);
    uint8_t *bo_bytes;
    size_t bn = file_bytes(bo, &bo_bytes);
    unlink(bo);
    kill(sv.pid, SIGHUP);
    for (int i = 0; i < 250 && scrape(sv.mport, "blush_reloads_total{result=\"done\"}") < 2; i++) usleep(20000);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_reloads_total{result=\"done\"}"), 2);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_subjects_kept_total"), 1);
    ASSERT(subject_listed(&c, "hero"));
    ASSERT(!subject_listed(&c, "bo")); /* removed, not unreadable: gone */
    cl_close(&c);
    stop_server(&sv);
    test_write_file(bo, bo_bytes, bn);
    free(bo_bytes);
    unlink(path);
}

/* ------------------------------------------------------------------ */
/* --metrics under a flood                                             */

/* 1100 idle connections on --metrics (cap 16, 5 s timeout): /healthz and
 * /metrics are answered 200 every time, because the oldest idle
 * connection is closed to make room; the closes are counted and logged. */
static double metric_value(const char *body, const char *key);

static void test_healthz_served_through_idle_flood(void)
{
    raise_nofile(4096);
    srvtest_nofile = 1024;
    const char *extra[] = { "--metrics-max-connections", "16", "--metrics-timeout", "5000", NULL };
    server sv;
    start_server_args(&sv, extra, 1);
    enum { FLOOD = 1100 };
    static int fds[FLOOD];
    for (int i = 0; i < FLOOD; i++) fds[i] = open_nonblocking(sv.mport);
    usleep(300000);
    char body[4096];
    for (int i = 0; i < 5; i++) {
        /* -1 is no answer at all: the kernel's accept queue overflowed under
         * the burst and reset the probe before blushd saw it (a probe
         * retries as a kubelet's does). A 503 or any other answer fails. */
        int code = -1;
        for (int t = 0; t < 4 && code == -1; t++) {
            if (t) usleep(300000);
            code = http_exchange(sv.mport, "GET /healthz HTTP/1.0\r\n\r\n", body, sizeof body, 3000);
        }
        if (code != 200) test_fail_at(__FILE__, __LINE__, "try %d: /healthz answered %d under the flood: %s", i, code, body);
        /* More idle ones arrive between probes. */
        for (int k = 0; k < 40; k++) {
            int j = (i * 40 + k) % FLOOD;
            if (fds[j] >= 0) close(fds[j]);
            fds[j] = open_nonblocking(sv.mport);
        }
    }
    /* The last idle connections may still be completing their handshakes
     * (a SYN the full backlog dropped is sent again after a second), so
     * the scrape gets a second try on a new connection when the first
     * one saw no answer at all; a 503 or a wrong page still fails. */
    static char page[1 << 17];
    int code = -1;
    for (int t = 0; t < 3 && code == -1; t++) {
        code = http_exchange(sv.mport, "GET /metrics HTTP/1.0\r\n\r\n", page, sizeof page, 3000);
        if (code == -1) usleep(500000);
    }
    ASSERT_EQ_INT(code, 200);
    long evicted = (long)metric_value(page, "blush_metrics_evicted_total");
    printf("flood: %ld idle metrics connections closed to serve new ones\n", evicted);
    ASSERT_GT(evicted, 160); /* the kernel backlog holds back part of the flood */
    ASSERT_LT(metric_value(page, "blush_metrics_connections"), 18);
    ASSERT(log_contains(&sv, "closed the oldest idle one"));
    /* A protocol client is unaffected. */
    client c;
    hello(&c, sv.port);
    ping_ok(&c);
    cl_close(&c);
    for (int i = 0; i < FLOOD; i++)
        if (fds[i] >= 0) close(fds[i]);
    srvtest_nofile = 0;
    stop_server(&sv);
}

/* ------------------------------------------------------------------ */
/* Prometheus conventions                                              */

static double metric_value(const char *body, const char *key)
{
    char k[160];
    snprintf(k, sizeof k, "\n%s ", key);
    const char *at = strstr(body, k);
    if (!at) test_fail_at(__FILE__, __LINE__, "metric %s missing", key);
    return strtod(at + strlen(k), NULL);
}

static void upload_px(client *c, const char *name, const float *px, int expect_ok)
{
    wire_msg m = { .type = WIRE_UPLOAD_NEUTRAL };
    m.u.upload.new_subject = wire_cstr(name);
    m.u.upload.source_subject = wire_cstr("ann");
    m.u.upload.width = 32;
    m.u.upload.height = 24;
    m.u.upload.pixels = px;
    uint32_t id = cl_send(c, &m);
    if (expect_ok) EXPECT_REPLY(c, WIRE_OK, id);
    else EXPECT_REPLY(c, WIRE_ERROR, id);
}

static void test_prometheus_conventions(void)
{
    srvtest_livelink_rig = "ann/live";
    server sv;
    start_server_args(&sv, NULL, 1);
    char *body = scrape_all(sv.mport);
    ASSERT_STR_CONTAINS(body, "# TYPE process_cpu_seconds_total counter");
    ASSERT(metric_value(body, "process_cpu_seconds_total") >= 0);
    double rss = metric_value(body, "process_resident_memory_bytes");
    ASSERT_GT(rss, 1 << 20);
    double fds = metric_value(body, "process_open_fds");
    ASSERT_GT(fds, 4); /* stdio, the loop, three listeners */
    ASSERT_LT(fds, 200);
    ASSERT_EQ_INT((long)metric_value(body, "process_max_fds") > 0, 1);
    double start = metric_value(body, "process_start_time_seconds");
    double now = (double)time(NULL);
    ASSERT(start <= now + 1 && start > now - 120);
    /* version and commit: the configured commit, or "unknown" outside git. */
    const char *bi = strstr(body, "\nblush_build_info{version=\"" BLUSH_VERSION "\",commit=\"");
    ASSERT(bi);
    const char *cm = strstr(bi, "commit=\"") + 8;
    size_t cl = strcspn(cm, "\"");
    ASSERT(strncmp(cm, "unknown", 7) == 0 || (cl >= 7 && strspn(cm, "0123456789abcdef") == cl));
    ASSERT_STR_CONTAINS(bi, "} 1\n");
    ASSERT_EQ_INT(metric_value(body, "blush_uploads_total{result=\"stored\"}"), 0);
    /* An upload is counted; so are Live Link datagrams by source. */
    client c;
    hello(&c, sv.port);
    float px[32 * 24];
    for (int i = 0; i < 32 * 24; i++) px[i] = 0.04f + 0.0001f * (float)(i % 89);
    upload_px(&c, "carl", px, 1);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_uploads_total{result=\"stored\"}"), 1);
    wire_ll_packet p;
    memset(&p, 0, sizeof p);
    p.device = wire_cstr("dev");
    p.subject = wire_cstr("s");
    p.rate_num = 60;
    p.rate_den = 1;
    p.count = WIRE_NCURVES;
    uint8_t buf[512];
    int u = socket(AF_INET, SOCK_DGRAM, 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)sv.uport),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    for (int i = 0; i < 3; i++) {
        p.frame = (uint32_t)i + 1;
        int n = wire_ll_write(&p, buf, sizeof buf);
        ASSERT_EQ_INT(sendto(u, buf, (size_t)n, 0, (struct sockaddr *)&a, sizeof a), n);
    }
    ASSERT_EQ_INT(sendto(u, "junk", 4, 0, (struct sockaddr *)&a, sizeof a), 4);
    const char *ak = "blush_livelink_packets_total{source=\"127.0.0.1\",result=\"applied\"}";
    for (int i = 0; i < 100 && scrape(sv.mport, ak) < 3; i++) usleep(20000);
    ASSERT_EQ_INT(scrape(sv.mport, ak), 3);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_packets_total{source=\"127.0.0.1\",result=\"dropped\"}"), 1);
    close(u);
    cl_close(&c);
    stop_server(&sv);
    srvtest_livelink_rig = NULL;
    char path[800];
    snprintf(path, sizeof path, "%s/carl.exr", subjects_dir);
    unlink(path);
}

/* ------------------------------------------------------------------ */
/* Live Link start-up                                                  */

static void test_livelink_startup(void)
{
    if (!subjects_dir[0]) make_subjects();
    char bin[600], cmd[2400], out[8192];
    test_bin_path("blushd", bin, sizeof bin);
    /* No --livelink-rig: refused before any "listening". */
    snprintf(cmd, sizeof cmd, "%s --subjects %s --listen 127.0.0.1:0 --livelink 127.0.0.1:0 2>&1", bin, subjects_dir);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    ASSERT_STR_CONTAINS(out, "--livelink-rig SUBJECT/INSTANCE is required");
    if (strstr(out, "listening")) test_fail_at(__FILE__, __LINE__, "listened before refusing:\n%s", out);
    snprintf(cmd, sizeof cmd, "%s --subjects %s --listen 127.0.0.1:0 --livelink 127.0.0.1:0 --livelink-rig nobody/x 2>&1",
             bin, subjects_dir);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    ASSERT(!strstr(out, "listening"));
    /* Every interface with the default allow list: a loud warning at start.
     * (Only loopback sends here.) */
    const char *extra[] = { "--livelink", "0.0.0.0:0", "--livelink-rig", "ann/live", NULL };
    server sv;
    start_server_args(&sv, extra, 1);
    ASSERT(wait_log(&sv, "WARNING: --livelink 0.0.0.0:0 receives on every interface, but only loopback", 5000));
    ASSERT(log_contains(&sv, "--livelink-allow"));
    stop_server(&sv);
    /* With an allow list that leaves loopback out, loopback's datagrams are
     * dropped and counted by source. */
    const char *extra2[] = { "--livelink", "127.0.0.1:0", "--livelink-rig", "ann/live", "--livelink-allow",
                             "10.0.0.0/8", "--livelink-port-file", NULL, NULL };
    char upf[700];
    snprintf(upf, sizeof upf, "%s/ll-port", test_tmpdir());
    extra2[7] = upf;
    unlink(upf);
    start_server_args(&sv, extra2, 1);
    int uport = 0;
    for (int i = 0; i < 100 && !uport; i++) {
        FILE *f = fopen(upf, "r");
        if (f) { if (fscanf(f, "%d", &uport) != 1) uport = 0; fclose(f); }
        if (!uport) usleep(20000);
    }
    ASSERT_GT(uport, 0);
    wire_ll_packet p;
    memset(&p, 0, sizeof p);
    p.device = wire_cstr("dev");
    p.subject = wire_cstr("s");
    p.rate_num = 60;
    p.rate_den = 1;
    p.count = WIRE_NCURVES;
    uint8_t buf[512];
    int n = wire_ll_write(&p, buf, sizeof buf);
    int u = socket(AF_INET, SOCK_DGRAM, 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)uport),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    for (int i = 0; i < 2; i++) ASSERT_EQ_INT(sendto(u, buf, (size_t)n, 0, (struct sockaddr *)&a, sizeof a), n);
    const char *dk = "blush_livelink_packets_total{source=\"127.0.0.1\",result=\"dropped\"}";
    for (int i = 0; i < 100 && scrape(sv.mport, dk) < 2; i++) usleep(20000);
    ASSERT_EQ_INT(scrape(sv.mport, dk), 2);
    ASSERT(log_contains(&sv, "source 127.0.0.1 not in --livelink-allow 10.0.0.0/8"));
    close(u);
    stop_server(&sv);
}

/* A recording cut short is named as such; --partial plays the frames
 * before the cut. `livelink bench` that sees no packet prints its error
 * and no "nan" lines. */
static void test_livelink_client_cut_and_bench(void)
{
    char src[1024], cut[800], cmd[6000], out[8192], client_bin[600];
    test_source_path("tests/data/livelink/debug-jawopen.gesichter", src, sizeof src);
    test_bin_path("blush-client", client_bin, sizeof client_bin);
    snprintf(cut, sizeof cut, "%s/cut.gesichter", test_tmpdir());
    /* The decompressed recording less its last 100 bytes: frame data cut. */
    snprintf(cmd, sizeof cmd, "n=$(gzip -dc %s | wc -c); gzip -dc %s | head -c $((n - 100)) | gzip > %s", src, src, cut);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    snprintf(cmd, sizeof cmd, "%s livelink send %s --to 127.0.0.1:9 --rate 1000 2>&1", client_bin, cut);
    ASSERT(test_run_cmd(cmd, out, sizeof out) != 0);
    ASSERT_STR_CONTAINS(out, "the recording is cut short: it ends inside frame");
    ASSERT_STR_CONTAINS(out, "--partial plays them");
    ASSERT(!strstr(out, "past the end"));
    snprintf(cmd, sizeof cmd, "%s livelink send %s --to 127.0.0.1:9 --rate 5000 --partial --quiet 2>&1", client_bin, cut);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "is cut short: playing its");
    /* The gzip stream itself cut (a copy interrupted): the same plain words. */
    snprintf(cmd, sizeof cmd, "n=$(wc -c < %s); head -c $((n * 2 / 3)) %s > %s.gz && mv %s.gz %s", src, src, cut, cut, cut);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    snprintf(cmd, sizeof cmd, "%s livelink send %s --to 127.0.0.1:9 2>&1", client_bin, cut);
    ASSERT(test_run_cmd(cmd, out, sizeof out) != 0);
    ASSERT_STR_CONTAINS(out, "cut short");
    /* bench at an instance the receiver does not drive: no STATE shows a
     * packet; the error is printed, with no latency lines of nothing. */
    srvtest_livelink_rig = "ann/live";
    server sv;
    start_server_args(&sv, NULL, 0);
    snprintf(cmd, sizeof cmd, "%s --connect 127.0.0.1:%d livelink bench ann/other --to 127.0.0.1:%d --seconds 0.5 2>&1",
             client_bin, sv.port, sv.uport);
    ASSERT(test_run_cmd(cmd, out, sizeof out) != 0);
    ASSERT_STR_CONTAINS(out, "no STATE showed one");
    if (strstr(out, "nan")) test_fail_at(__FILE__, __LINE__, "bench printed nan:\n%s", out);
    stop_server(&sv);
    srvtest_livelink_rig = NULL;
}

/* ------------------------------------------------------------------ */
/* Uploads that do not look like skin                                  */

/* Half the map at 0 (what unmix gives a background or hair it cannot
 * reach): stored, with a logged warning naming docs/CAPTURE.md and a
 * count; a skin-like map gets neither. blush-client upload warns too. */
static void test_upload_unlike_skin_warns(void)
{
    server sv;
    start_server_args(&sv, NULL, 1);
    client c;
    hello(&c, sv.port);
    float px[32 * 24];
    for (int i = 0; i < 32 * 24; i++) px[i] = 0.04f + 0.0001f * (float)(i % 89);
    upload_px(&c, "skinlike", px, 1);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_uploads_unlike_skin_total"), 0);
    ASSERT(!log_contains(&sv, "does not look like skin"));
    for (int i = 0; i < 32 * 24; i++)
        if ((i / 32) % 2) px[i] = 0; /* every other row */
    upload_px(&c, "pasted", px, 1);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_uploads_unlike_skin_total"), 1);
    ASSERT(log_contains(&sv, "the neutral of \"pasted\" does not look like skin in UV layout: 50.0 %"));
    ASSERT(log_contains(&sv, "docs/CAPTURE.md"));
    ASSERT(subject_listed(&c, "pasted")); /* a warning, not a refusal */
    /* The client: the same check before sending. */
    rig_map hm;
    rig_error err;
    ASSERT_OK(rig_map_alloc(&hm, 32, 24, &err));
    memcpy(hm.data, px, sizeof px);
    char map[800], cmd[2000], out[8192], client_bin[600];
    snprintf(map, sizeof map, "%s/pasted_neutral.exr", test_tmpdir());
    rig_exr_channel ch = { "hemoglobin", hm.data };
    ASSERT_OK(rig_exr_write(map, 32, 24, &ch, 1, 0, &err));
    rig_map_free(&hm);
    test_bin_path("blush-client", client_bin, sizeof client_bin);
    snprintf(cmd, sizeof cmd, "%s --connect 127.0.0.1:%d upload pasted2 --source ann --neutral %s 2>&1", client_bin,
             sv.port, map);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "warning: ");
    ASSERT_STR_CONTAINS(out, "does not look like skin in UV layout");
    ASSERT_STR_CONTAINS(out, "docs/CAPTURE.md");
    ASSERT_STR_CONTAINS(out, "uploaded pasted2");
    cl_close(&c);
    stop_server(&sv);
    const char *made[] = { "skinlike", "pasted", "pasted2" };
    for (int i = 0; i < 3; i++) {
        char p[800];
        snprintf(p, sizeof p, "%s/%s.exr", subjects_dir, made[i]);
        unlink(p);
    }
}

static const test_case cases[] = {
    TEST(test_reload_keeps_half_copied_subject),
    TEST(test_healthz_served_through_idle_flood),
    TEST(test_prometheus_conventions),
    TEST(test_livelink_startup),
    TEST(test_livelink_client_cut_and_bench),
    TEST(test_upload_unlike_skin_warns),
    { 0 },
};

int main(int argc, char **argv)
{
    signal(SIGPIPE, SIG_IGN);
    return test_main(cases, argc, argv);
}
