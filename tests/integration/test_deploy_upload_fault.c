/* Atomic subject uploads under fault (deploy issue: replicas share one
 * subjects volume, so a replica that dies mid-upload must never leave a
 * subject that another replica cannot load).
 *
 * A loop starts blushd on a folder with a base subject, uploads a new
 * neutral map under one name ("upl") with UPLOAD_NEUTRAL over a raw socket
 * (the wire codec; blush-client has no upload command), and kills the
 * server with SIGKILL at a random moment: before the payload is complete,
 * while the transfer is computed, while the file is written, or after the
 * OK. After every kill it checks the folder:
 *   - every *.exr loads (rig_subject_read validates the whole file);
 *   - upl.exr is absent only if no upload ever completed, and otherwise
 *     holds exactly the neutral map of the previous stored version or of
 *     the upload just interrupted -- never anything else;
 *   - when the OK had arrived before the kill, it is the new one (OK means
 *     stored durably);
 *   - leftover temporary files never carry the .exr suffix the server loads;
 *   - the next server start loads the folder and lists upl iff it exists.
 * The loop is bounded (iterations and wall time) and prints how many kills
 * left the old and how many the new version. */
#include <arpa/inet.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "rig.h"
#include "test.h"
#include "wire.h"

#define SIZE 256
#define MAX_ITER 40
#define MAX_WALL_S 60.0
#define NEW_NAME "upl"

static char dir[1024], logpath[1100], portfile[1100];
static pid_t server = -1;
static int port;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

static void start_server(void)
{
    char blushd[1024];
    test_bin_path("blushd", blushd, sizeof blushd);
    if (access(blushd, X_OK) != 0) test_fail_at(__FILE__, __LINE__, "blushd is not built (%s)", blushd);
    unlink(portfile);
    server = fork();
    ASSERT(server >= 0);
    if (server == 0) {
        /* A failing case exits at once: the server must not outlive it. */
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        int fd = open(logpath, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) {
            dup2(fd, 1);
            dup2(fd, 2);
        }
        execl(blushd, "blushd", "--subjects", dir, "--listen", "127.0.0.1:0", "--port-file", portfile,
              (char *)NULL);
        _exit(127);
    }
    /* The port file appears (renamed into place) once the server listens. */
    for (int i = 0; i < 400; i++) {
        FILE *f = fopen(portfile, "r");
        if (f) {
            int ok = fscanf(f, "%d", &port) == 1;
            fclose(f);
            if (ok && port > 0) return;
        }
        int st;
        if (waitpid(server, &st, WNOHANG) == server) {
            server = -1;
            test_fail_at(__FILE__, __LINE__, "blushd exited at start (status %d; see %s)", st, logpath);
        }
        usleep(25000);
    }
    test_fail_at(__FILE__, __LINE__, "blushd wrote no port file within 10 s (see %s)", logpath);
}

static void kill_server(void)
{
    if (server <= 0) return;
    kill(server, SIGKILL);
    int st;
    waitpid(server, &st, 0);
    server = -1;
}

/* ---- a minimal blocking protocol client over the codec ---- */

typedef struct conn {
    int fd;
    uint8_t buf[1 << 16];
    size_t len;
} conn;

static int send_all(int fd, const uint8_t *p, size_t n)
{
    while (n) {
        ssize_t w = send(fd, p, n, MSG_NOSIGNAL);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return -1;
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

static int send_msg(conn *c, const wire_msg *m)
{
    uint8_t *b = NULL;
    size_t n = 0;
    if (wire_encode_alloc(m, &b, &n) < 0) return -1;
    int rc = send_all(c->fd, b, n);
    free(b);
    return rc;
}

/* Receives one message within timeout_ms: 1 and *m (valid until the next
 * call), 0 on timeout, -1 on close or a bad message. */
static int recv_msg(conn *c, wire_msg *m, int timeout_ms, size_t *used)
{
    for (;;) {
        if (c->len) {
            int rc = wire_parse(c->buf, c->len, 1u << 20, m, used);
            if (rc > 0) return 1;
            if (rc < 0) return -1;
        }
        if (c->len == sizeof c->buf) return -1;
        struct pollfd p = { .fd = c->fd, .events = POLLIN };
        int pr = poll(&p, 1, timeout_ms);
        if (pr == 0) return 0;
        if (pr < 0) return -1;
        ssize_t r = recv(c->fd, c->buf + c->len, sizeof c->buf - c->len, 0);
        if (r <= 0) return -1;
        c->len += (size_t)r;
    }
}

static void consume(conn *c, size_t used)
{
    memmove(c->buf, c->buf + used, c->len - used);
    c->len -= used;
}

static void connect_hello(conn *c)
{
    c->len = 0;
    c->fd = socket(AF_INET, SOCK_STREAM, 0);
    ASSERT(c->fd >= 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ASSERT_OK(connect(c->fd, (struct sockaddr *)&a, sizeof a));
    wire_msg h = { .type = WIRE_HELLO, .id = 1 };
    memcpy(h.u.hello.magic, WIRE_MAGIC, 4);
    h.u.hello.major = WIRE_MAJOR;
    h.u.hello.minor = WIRE_MINOR;
    h.u.hello.token = (wire_str){ "fault-test", 10 };
    h.u.hello.client_name = (wire_str){ "upload-fault", 12 };
    ASSERT_OK(send_msg(c, &h));
    wire_msg m;
    size_t used;
    ASSERT_EQ_INT(recv_msg(c, &m, 5000, &used), 1);
    ASSERT_EQ_INT(m.type, WIRE_WELCOME);
    ASSERT_GE(m.u.welcome.role, WIRE_ROLE_OPERATOR);
    consume(c, used);
}

/* LIST: does the server list `name`? */
static int lists(conn *c, const char *name)
{
    wire_msg l = { .type = WIRE_LIST, .id = 2 };
    ASSERT_OK(send_msg(c, &l));
    wire_msg m;
    size_t used;
    ASSERT_EQ_INT(recv_msg(c, &m, 5000, &used), 1);
    ASSERT_EQ_INT(m.type, WIRE_SUBJECTS);
    wire_subjects_iter it;
    wire_subject_info si;
    int found = 0;
    wire_subjects_iter_init(&it, &m.u.subjects);
    while (wire_subjects_next(&it, &si) > 0) found |= wire_str_eq(si.name, name);
    consume(c, used);
    return found;
}

/* ---- the folder ---- */

/* Which version upl.exr holds: -1 absent, else the index v in [0, nv) of
 * maps[v] it matches exactly; fails the test when it does not load or
 * matches none of the candidates. */
static int stored_version(float *const *maps, const int *cand, int ncand)
{
    char path[1200];
    snprintf(path, sizeof path, "%s/%s.exr", dir, NEW_NAME);
    if (access(path, F_OK) != 0) return -1;
    rig_subject *s = NULL;
    rig_error err;
    if (rig_subject_read(path, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s does not load: %s", path, err.msg);
    ASSERT_EQ_INT(s->width, SIZE);
    ASSERT_EQ_INT(s->height, SIZE);
    int found = -2;
    for (int k = 0; k < ncand && found < 0; k++) {
        if (cand[k] < 0) continue;
        if (!memcmp(s->neutral, maps[cand[k]], sizeof(float) * SIZE * SIZE)) found = cand[k];
    }
    rig_subject_free(s);
    if (found < 0) test_fail_at(__FILE__, __LINE__, "%s holds neither the old nor the new neutral map", path);
    return found;
}

/* Every *.exr in the folder loads; counts temporary leftovers. */
static int check_folder(void)
{
    DIR *d = opendir(dir);
    ASSERT(d != NULL);
    struct dirent *e;
    int leftovers = 0;
    while ((e = readdir(d))) {
        size_t n = strlen(e->d_name);
        if (e->d_name[0] == '.' && (n == 1 || (n == 2 && e->d_name[1] == '.'))) continue;
        if (n > 4 && !strcmp(e->d_name + n - 4, ".exr")) {
            char path[1400];
            snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
            rig_subject *s = NULL;
            rig_error err;
            if (rig_subject_read(path, &s, &err) < 0)
                test_fail_at(__FILE__, __LINE__, "%s does not load after a kill: %s", path, err.msg);
            rig_subject_free(s);
        } else {
            leftovers++;
        }
    }
    closedir(d);
    return leftovers;
}

static void test_upload_killed_at_random_moments(void)
{
    char blush[1024], cmd[4096], out[4096];
    snprintf(dir, sizeof dir, "%s/subjects", test_tmpdir());
    snprintf(logpath, sizeof logpath, "%s/blushd.log", test_tmpdir());
    snprintf(portfile, sizeof portfile, "%s/port", test_tmpdir());
    mkdir(dir, 0777);
    test_bin_path("blush", blush, sizeof blush);
    snprintf(cmd, sizeof cmd, "'%s' synth --out '%s/synth' --size %d --seed 3 2>&1 && cp '%s/synth/subject.exr' '%s/base.exr'",
             blush, test_tmpdir(), SIZE, test_tmpdir(), dir);
    int rc = test_run_cmd(cmd, out, sizeof out);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "blush synth failed (%d): %s", rc, out);

    char basepath[1200];
    snprintf(basepath, sizeof basepath, "%s/base.exr", dir);
    rig_subject *base = NULL;
    rig_error err;
    if (rig_subject_read(basepath, &base, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    /* Upload k carries the base neutral scaled by its own factor, so each
     * version is recognisable bit for bit in the stored subject. */
    float *maps[MAX_ITER + 1];
    for (int k = 0; k <= MAX_ITER; k++) {
        maps[k] = malloc(sizeof(float) * SIZE * SIZE);
        ASSERT(maps[k] != NULL);
        float f = 0.8f + 0.005f * (float)k;
        for (int i = 0; i < SIZE * SIZE; i++) maps[k][i] = base->neutral[i] * f;
    }
    rig_subject_free(base);

    wire_msg up = { .type = WIRE_UPLOAD_NEUTRAL, .id = 9 };
    up.u.upload.new_subject = (wire_str){ NEW_NAME, (uint16_t)strlen(NEW_NAME) };
    up.u.upload.source_subject = (wire_str){ "base", 4 };
    up.u.upload.width = SIZE;
    up.u.upload.height = SIZE;

    /* A clean upload first (version 0), timed: the kills are spread over
     * one and a half times its length. */
    conn *c = calloc(1, sizeof *c);
    ASSERT(c != NULL);
    start_server();
    connect_hello(c);
    ASSERT(!lists(c, NEW_NAME));
    up.u.upload.pixels = maps[0];
    double t0 = now_s();
    ASSERT_OK(send_msg(c, &up));
    wire_msg m;
    size_t used;
    ASSERT_EQ_INT(recv_msg(c, &m, 30000, &used), 1);
    if (m.type == WIRE_ERROR) {
        char msg[1100];
        wire_str_copy(msg, sizeof msg, m.u.error.message);
        test_fail_at(__FILE__, __LINE__, "clean upload refused: %s %s", wire_code_name(m.u.error.code), msg);
    }
    ASSERT_EQ_INT(m.type, WIRE_OK);
    double t_upload = now_s() - t0;
    consume(c, used);
    ASSERT(lists(c, NEW_NAME));
    close(c->fd);
    kill_server();
    int cand0[1] = { 0 };
    ASSERT_EQ_INT(stored_version(maps, cand0, 1), 0);
    printf("clean upload of %dx%d: %.1f ms to OK\n", SIZE, SIZE, t_upload * 1e3);
    fflush(stdout); /* the runner's child ends with _exit */

    /* The random moments: a fixed seed, so a failure can be replayed. */
    unsigned seed = 12345;
    int stored = 0, kept_old = 0, got_new = 0, acked = 0, partial = 0, leftovers = 0, iters = 0;
    size_t msglen = WIRE_HEADER_SIZE + 2 + strlen(NEW_NAME) + 2 + 4 + 4 + (size_t)SIZE * SIZE * 4;
    double wall0 = now_s();
    for (int k = 1; k <= MAX_ITER && now_s() - wall0 < MAX_WALL_S; k++) {
        iters++;
        start_server();
        connect_hello(c);
        /* The server lists upl exactly when its file exists. */
        ASSERT_EQ_INT(lists(c, NEW_NAME), stored >= 0);
        up.u.upload.pixels = maps[k];
        int got_ok = 0;
        if (k % 5 == 0) {
            /* Killed while the payload is still arriving. */
            uint8_t *b = NULL;
            size_t n = 0;
            ASSERT_OK(wire_encode_alloc(&up, &b, &n));
            ASSERT_EQ_INT(n, msglen);
            size_t cut = (size_t)(rand_r(&seed) % (unsigned)(n - 1)) + 1;
            ASSERT_OK(send_all(c->fd, b, cut));
            free(b);
            usleep((useconds_t)(rand_r(&seed) % 20000));
            partial++;
        } else {
            ASSERT_OK(send_msg(c, &up));
            double delay = t_upload * 1.5 * (double)rand_r(&seed) / (double)RAND_MAX;
            double until = now_s() + delay;
            /* Wait out the delay watching for the OK (it may come first). */
            while (!got_ok) {
                int left = (int)((until - now_s()) * 1e3);
                if (left < 0) break;
                int r = recv_msg(c, &m, left, &used);
                if (r <= 0) break;
                if (m.type == WIRE_OK && m.id == 9) got_ok = 1;
                else if (m.type == WIRE_ERROR) {
                    char msg[1100];
                    wire_str_copy(msg, sizeof msg, m.u.error.message);
                    test_fail_at(__FILE__, __LINE__, "upload %d refused: %s %s", k, wire_code_name(m.u.error.code), msg);
                }
                consume(c, used);
            }
            if (!got_ok) usleep((useconds_t)(rand_r(&seed) % 500));
        }
        kill_server();
        close(c->fd);
        leftovers = check_folder();
        int cand[2] = { stored, k };
        int v = stored_version(maps, cand, 2);
        ASSERT(v == stored || v == k);
        if (got_ok) {
            acked++;
            if (v != k) test_fail_at(__FILE__, __LINE__, "upload %d was acknowledged but the old version is on disk", k);
        }
        if (k % 5 == 0) ASSERT_EQ_INT(v, stored); /* nothing to store from half a message */
        if (v == k) got_new++;
        else kept_old++;
        stored = v;
    }
    /* The last state serves: a fresh server loads it and lists it. */
    start_server();
    connect_hello(c);
    ASSERT(lists(c, NEW_NAME));
    close(c->fd);
    kill_server();
    printf("%d kills during uploads (%d mid-payload): %d left the old subject, %d the complete new one "
           "(%d of them after the OK); %d temporary leftovers, none named *.exr; every subject loads\n",
           iters, partial, kept_old, got_new, acked, leftovers);
    fflush(stdout);
    /* The random moments must have hit both outcomes, or the test proved
     * nothing about the window in between. */
    ASSERT_GT(kept_old, 0);
    ASSERT_GT(got_new, 0);
    for (int k = 0; k <= MAX_ITER; k++) free(maps[k]);
    free(c);
}

static const test_case cases[] = {
    TEST(test_upload_killed_at_random_moments),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
