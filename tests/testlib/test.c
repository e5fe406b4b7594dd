#include "test.h"

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdarg.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static char tmpdir[512];

void test_fail_at(const char *file, int line, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "  FAIL %s:%d: ", file, line);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    fflush(stdout);
    fflush(stderr);
    _exit(1);
}

const char *test_tmpdir(void)
{
    if (!tmpdir[0]) {
        const char *base = getenv("TMPDIR");
        snprintf(tmpdir, sizeof tmpdir, "%s/blush-test-XXXXXX", base ? base : "/tmp");
        if (!mkdtemp(tmpdir)) test_fail_at(__FILE__, __LINE__, "mkdtemp: %s", strerror(errno));
    }
    return tmpdir;
}

static void remove_tmpdir(void)
{
    if (tmpdir[0]) {
        char cmd[600];
        snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmpdir);
        if (system(cmd) != 0) fprintf(stderr, "could not remove %s\n", tmpdir);
        tmpdir[0] = 0;
    }
}

const char *test_source_path(const char *rel, char *buf, size_t len)
{
    const char *root = getenv("BLUSH_SOURCE_DIR");
    snprintf(buf, len, "%s/%s", root ? root : BLUSH_SOURCE_DIR, rel);
    return buf;
}

const char *test_bin_path(const char *prog, char *buf, size_t len)
{
    const char *bin = getenv("BLUSH_BIN_DIR");
    snprintf(buf, len, "%s/%s", bin ? bin : "build/bin", prog);
    return buf;
}

int test_run_cmd(const char *cmd, char *out, size_t outlen)
{
    FILE *p = popen(cmd, "r");
    if (!p) return -1;
    size_t n = 0;
    if (out && outlen) {
        n = fread(out, 1, outlen - 1, p);
        out[n] = 0;
    }
    char sink[4096];
    while (fread(sink, 1, sizeof sink, p) > 0) {}
    int st = pclose(p);
    if (st == -1 || !WIFEXITED(st)) return -1;
    return WEXITSTATUS(st);
}

void test_print_tail(const char *path, int max_lines)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "  (no %s: %s)\n", path, strerror(errno));
        return;
    }
    /* The last 16 KiB hold the lines wanted on any log a test makes. */
    static char buf[16384];
    long off = 0;
    if (fseek(f, 0, SEEK_END) == 0) {
        long size = ftell(f);
        off = size > (long)sizeof buf - 1 ? size - (long)sizeof buf + 1 : 0;
    }
    fseek(f, off, SEEK_SET);
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    size_t from = n;
    int lines = 0;
    if (from > 0 && buf[from - 1] == '\n') from--;
    while (from > 0 && lines < max_lines) {
        from--;
        if (buf[from] == '\n') lines++;
    }
    if (buf[from] == '\n') from++;
    fprintf(stderr, "  ---- last lines of %s ----\n%s%s  ----\n", path, buf + from,
            n && buf[n - 1] != '\n' ? "\n" : "");
}

static int read_port(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    int p = -1;
    if (fscanf(f, "%d", &p) != 1 || p < 0 || p > 65535) p = -1;
    fclose(f);
    return p;
}

double test_now_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e3 + (double)t.tv_nsec / 1e6;
}

void test_write_file_at(const char *file, int line, const char *path, const void *p, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f) test_fail_at(file, line, "cannot write %s: %s", path, strerror(errno));
    size_t w = fwrite(p, 1, n, f);
    if (fclose(f) != 0 || w != n) test_fail_at(file, line, "short write to %s: %zu of %zu bytes", path, w, n);
}

void test_blushd_start_at(const char *file, int line, test_blushd *d, const test_blushd_spec *spec)
{
    memset(d, 0, sizeof *d);
    char bin[600], portfile[700];
    test_bin_path("blushd", bin, sizeof bin);
    if (access(bin, X_OK) != 0) test_fail_at(file, line, "no server at %s", bin);
    snprintf(d->log, sizeof d->log, "%s", spec->log ? spec->log : "");
    if (!spec->log) snprintf(d->log, sizeof d->log, "%s/blushd.log", test_tmpdir());
    snprintf(portfile, sizeof portfile, "%s", spec->port_file ? spec->port_file : "");
    if (!spec->port_file) snprintf(portfile, sizeof portfile, "%s/blushd.port", test_tmpdir());
    /* A file left by an earlier start would pass for this one's. */
    unlink(portfile);
    int nmore = 0;
    for (; spec->more_port_files && spec->more_port_files[nmore]; nmore++) unlink(spec->more_port_files[nmore]);

    enum { MAX_ARGS = 64 };
    const char *argv[MAX_ARGS + 4];
    int n = 0;
    argv[n++] = bin;
    for (int i = 0; spec->args && spec->args[i]; i++) {
        if (n == MAX_ARGS) test_fail_at(file, line, "more than %d blushd arguments", MAX_ARGS);
        argv[n++] = spec->args[i];
    }
    argv[n++] = "--port-file";
    argv[n++] = portfile;
    argv[n] = NULL;

    fflush(NULL);
    pid_t pid = fork();
    if (pid < 0) test_fail_at(file, line, "fork: %s", strerror(errno));
    if (pid == 0) {
        /* Dies with the test case, even one killed by its timeout. */
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        int fd = open(d->log, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) {
            dup2(fd, 2);
            dup2(fd, 1);
            if (fd > 2) close(fd);
        }
        if (spec->in_child) spec->in_child(spec->user);
        execv(bin, (char *const *)argv);
        fprintf(stderr, "exec %s: %s\n", bin, strerror(errno));
        _exit(127);
    }
    d->pid = pid;

    int timeout_ms = spec->timeout_ms > 0 ? spec->timeout_ms : 10000;
    double end = test_now_ms() + timeout_ms;
    for (;;) {
        int port = read_port(portfile), up = port >= 0;
        for (int i = 0; up && i < nmore; i++) {
            int p = read_port(spec->more_port_files[i]);
            up = p > 0;
            if (spec->more_ports) spec->more_ports[i] = p;
        }
        if (up) {
            d->port = port;
            return;
        }
        int st;
        if (waitpid(pid, &st, WNOHANG) == pid) {
            d->pid = 0;
            test_print_tail(d->log, 30);
            if (WIFEXITED(st))
                test_fail_at(file, line, "blushd exited with status %d before writing its port (log %s)",
                             WEXITSTATUS(st), d->log);
            test_fail_at(file, line, "blushd died of signal %d before writing its port (log %s)",
                         WIFSIGNALED(st) ? WTERMSIG(st) : 0, d->log);
        }
        if (test_now_ms() > end) break;
        usleep(10000);
    }
    kill(pid, SIGKILL);
    waitpid(pid, NULL, 0);
    d->pid = 0;
    test_print_tail(d->log, 30);
    test_fail_at(file, line, "blushd wrote no port to %s%s within %d ms (log %s)", portfile,
                 nmore ? " and its other port files" : "", timeout_ms, d->log);
}

int test_blushd_stop(test_blushd *d, int sig, int timeout_ms)
{
    if (d->pid <= 0) return -3;
    kill(d->pid, sig);
    double end = test_now_ms() + timeout_ms;
    int st = 0, rc = -2;
    for (;;) {
        pid_t r = waitpid(d->pid, &st, WNOHANG);
        if (r == d->pid) {
            rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
            break;
        }
        if (r < 0 && errno != EINTR) {
            rc = -3; /* not a child of this process (reaped already) */
            break;
        }
        if (test_now_ms() > end) {
            kill(d->pid, SIGKILL);
            waitpid(d->pid, NULL, 0);
            break;
        }
        usleep(10000);
    }
    d->pid = 0;
    return rc;
}

static int run_case(const test_case *tc, int timeout_s)
{
    fflush(stdout);
    pid_t pid = fork();
    if (pid < 0) return -1;
    if (pid == 0) {
        alarm((unsigned)timeout_s);
        atexit(remove_tmpdir);
        tc->fn();
        remove_tmpdir();
        fflush(stdout);
        _exit(0);
    }
    int st = 0;
    while (waitpid(pid, &st, 0) < 0 && errno == EINTR) {}
    if (WIFEXITED(st)) return WEXITSTATUS(st) == 0 ? 0 : -1;
    if (WIFSIGNALED(st))
        fprintf(stderr, "  case died with signal %d%s\n", WTERMSIG(st),
                WTERMSIG(st) == SIGALRM ? " (timeout)" : "");
    return -1;
}

int test_main(const test_case *cases, int argc, char **argv)
{
    const char *t = getenv("TEST_TIMEOUT_S");
    int timeout_s = t ? atoi(t) : 300;
    int passed = 0, failed = 0;
    for (const test_case *tc = cases; tc->name; tc++) {
        if (argc > 1) {
            int wanted = 0;
            for (int i = 1; i < argc; i++) wanted |= strcmp(argv[i], tc->name) == 0;
            if (!wanted) continue;
        }
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        int rc = run_case(tc, timeout_s);
        clock_gettime(CLOCK_MONOTONIC, &b);
        double ms = (b.tv_sec - a.tv_sec) * 1e3 + (b.tv_nsec - a.tv_nsec) / 1e6;
        printf("%s %s (%.0f ms)\n", rc == 0 ? "ok  " : "FAIL", tc->name, ms);
        if (rc == 0) passed++; else failed++;
    }
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
