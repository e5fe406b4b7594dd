/* blush-client set against a real blushd (issue 14, items 3, 4 and 13):
 * it prints the state as applied (weights over a sum of 1 divided by it);
 * on a shared instance nobody else holds it warns that the state ends with
 * the command (exit 0), and with --strict sets nothing and exits 1; with a
 * holder (a library client here, as a watch or a viewer would be) it says
 * nothing of the kind and the state is what the holder's frames show. */
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>
#include <uv.h>

#include "blush_client.h"
#include "test.h"

static char subjects_dir[1024];
static int port;
static test_blushd server;

static void start_server(void)
{
    char blush[1024], cmd[4096], out[4096];
    test_bin_path("blush", blush, sizeof blush);
    snprintf(subjects_dir, sizeof subjects_dir, "%s/subjects", test_tmpdir());
    mkdir(subjects_dir, 0777);
    snprintf(cmd, sizeof cmd, "'%s' synth --out '%s/s' --size 32 --seed 2 2>&1 && cp '%s/s/subject.exr' '%s/t.exr'",
             blush, test_tmpdir(), test_tmpdir(), subjects_dir);
    if (test_run_cmd(cmd, out, sizeof out) != 0) test_fail_at(__FILE__, __LINE__, "%s: %s", cmd, out);
    const char *args[] = { "--subjects", subjects_dir, "--listen", "127.0.0.1:0", NULL };
    test_blushd_start(&server, &(test_blushd_spec){ .args = args });
    port = server.port;
}

static void stop_server(void) { test_blushd_stop(&server, SIGTERM, 10000); }

static int client(const char *args, char *out, size_t outlen)
{
    char bin[1024], cmd[8192];
    test_bin_path("blush-client", bin, sizeof bin);
    snprintf(cmd, sizeof cmd, "'%s' --connect 127.0.0.1:%d %s 2>&1", bin, port, args);
    return test_run_cmd(cmd, out, outlen);
}

/* A holder of t/held: opened through the library and kept open. */
typedef struct holder {
    uv_loop_t loop;
    blush_client *c;
    int opened, holders, frames;
    uint32_t seq;
    float first_px;
} holder;

static void on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                    const blush_client_rig_info *info, void *user)
{
    (void)c; (void)e; (void)rig;
    holder *h = user;
    h->opened = status == 0 ? 1 : -1;
    if (info) h->holders = info->holders;
}

static void on_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    (void)c;
    holder *h = user;
    h->frames++;
    h->seq = f->state_seq;
    float v;
    memcpy(&v, f->data, sizeof v);
    h->first_px = v;
}

static void pump(holder *h, int (*until)(const holder *), double seconds)
{
    uint64_t end = blush_client_now() + (uint64_t)(seconds * 1e9);
    while (!until(h) && blush_client_now() < end) {
        uv_run(&h->loop, UV_RUN_NOWAIT);
        usleep(1000);
    }
}

static int is_open(const holder *h) { return h->opened != 0; }
static int seq_moved(const holder *h) { return h->seq > 0; }

static void test_set_prints_applied_state_and_warns_when_alone(void)
{
    start_server();
    char out[8192];
    /* Alone on a shared instance: warned, still set, exit 0; the applied
     * state is printed with the division by the sum said. */
    ASSERT_EQ_INT(client("set t/lonely anger=1 happiness=1", out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "set t/lonely: anger=0.5 happiness=0.5, global scale 1 (the weights sum to 2 > 1");
    ASSERT_STR_CONTAINS(out, "blush-client set: warning: t/lonely: nobody else holds t/lonely open");
    /* --strict: an error, exit 1, and nothing is applied (no "set ..." line). */
    ASSERT_EQ_INT(client("set t/lonely anger=1 --strict", out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "blush-client set: error: t/lonely: nobody else holds t/lonely open");
    if (strstr(out, "set t/lonely: anger")) test_fail_at(__FILE__, __LINE__, "--strict applied the state: %s", out);
    ASSERT_EQ_INT(client("set t anger=1 --strict", out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "private rig");

    /* Held by another connection: no warning, and the holder sees the state. */
    holder h = { 0 };
    uv_loop_init(&h.loop);
    blush_client_config cfg = { .host = "127.0.0.1", .port = port, .reconnect = -1, .on_frame = on_frame, .user = &h };
    blush_client_error err;
    ASSERT_OK(blush_client_create(&h.loop, &cfg, &h.c, &err));
    uint32_t rig, stream;
    ASSERT_OK(blush_client_open(h.c, "t", "held", on_open, &h, &rig));
    blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN, .encoding = BLUSH_CLIENT_ENC_F32 };
    ASSERT_OK(blush_client_subscribe(h.c, rig, &sp, NULL, NULL, &stream));
    pump(&h, is_open, 10);
    ASSERT_EQ_INT(h.opened, 1);
    ASSERT_EQ_INT(h.holders, 1); /* the first holder is alone */
    ASSERT_EQ_INT(client("set t/held anger=0.4 --strict", out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "set t/held: anger=0.4, global scale 1\n");
    if (strstr(out, "warning") || strstr(out, "sum")) test_fail_at(__FILE__, __LINE__, "unexpected: %s", out);
    pump(&h, seq_moved, 10);
    ASSERT(h.seq > 0); /* the held rig's state changed */
    blush_client_destroy(h.c);
    uv_run(&h.loop, UV_RUN_DEFAULT);
    uv_loop_close(&h.loop);
    stop_server();
}

static const test_case cases[] = {
    TEST(test_set_prints_applied_state_and_warns_when_alone),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
