#include "test.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <signal.h>
#include <stdarg.h>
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

int test_free_port(void)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) test_fail_at(__FILE__, __LINE__, "socket: %s", strerror(errno));
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    if (bind(fd, (struct sockaddr *)&a, sizeof a) != 0) test_fail_at(__FILE__, __LINE__, "bind: %s", strerror(errno));
    socklen_t l = sizeof a;
    getsockname(fd, (struct sockaddr *)&a, &l);
    close(fd);
    return ntohs(a.sin_port);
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
