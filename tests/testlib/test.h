/* Minimal test runner shared by every test program.
 *
 * A program lists its cases and hands them to test_main():
 *
 *     static void test_stats_box(void) { ASSERT_NEAR(a, b, 1e-6); }
 *     static const test_case cases[] = { TEST(test_stats_box), {0} };
 *     int main(int argc, char **argv) { return test_main(cases, argc, argv); }
 *
 * `prog NAME` runs one case. Each case runs in a forked child with a timeout
 * (TEST_TIMEOUT_S, default 300 s), so one crash or hang fails only that case.
 * Assertions print both operands. The last line is "N passed, N failed". */
#ifndef BLUSH_TEST_H
#define BLUSH_TEST_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>

typedef struct test_case {
    const char *name;
    void (*fn)(void);
} test_case;

#define TEST(fn) { #fn, fn }

int test_main(const test_case *cases, int argc, char **argv);
void test_fail_at(const char *file, int line, const char *fmt, ...)
    __attribute__((format(printf, 3, 4), noreturn));

/* A fresh temporary folder for this test case, removed at exit. */
const char *test_tmpdir(void);
/* Path under the source tree (BLUSH_SOURCE_DIR). */
const char *test_source_path(const char *rel, char *buf, size_t len);
/* Path to a built program (BLUSH_BIN_DIR). */
const char *test_bin_path(const char *prog, char *buf, size_t len);
/* Runs a shell command, returns its exit status (or -1), output to a file. */
int test_run_cmd(const char *cmd, char *out, size_t outlen);
/* Prints the last max_lines lines of a file (a server's log) to stderr. */
void test_print_tail(const char *path, int max_lines);
/* Writes n bytes to path (created or truncated); fails the case if it
 * cannot. */
void test_write_file_at(const char *file, int line, const char *path, const void *p, size_t n);
#define test_write_file(path, p, n) test_write_file_at(__FILE__, __LINE__, (path), (p), (n))
/* The monotonic clock in milliseconds: for elapsed times within a case. */
double test_now_ms(void);

/* blushd as a child of the test case. It is started with --port-file and a
 * listener on port 0 (or a unix: path), and counts as up once the port file
 * holds the port it bound: a port picked beforehand and handed over could be
 * taken by a parallel test in between, and a "can I connect" probe would
 * then find that test's server. */
typedef struct test_blushd {
    pid_t pid;     /* 0 when not running */
    int port;      /* the TCP port it bound; 0 for a unix: listener */
    char log[700]; /* its stdout and stderr, appended */
} test_blushd;

/* What to start; zero fields take the defaults. */
typedef struct test_blushd_spec {
    /* blushd's arguments after the program name, NULL-terminated, with a
     * --listen (127.0.0.1:0 or unix:PATH); --port-file is added here. */
    const char *const *args;
    const char *log;       /* default TMPDIR/blushd.log */
    const char *port_file; /* default TMPDIR/blushd.port */
    /* Port files that args name (--metrics-port-file ...): each must hold a
     * port > 0 before blushd counts as up; more_ports[i] gets it. */
    const char *const *more_port_files;
    int *more_ports;
    /* Runs in the child just before exec (limits, environment). */
    void (*in_child)(void *user);
    void *user;
    int timeout_ms; /* for the port files; default 10000 */
} test_blushd_spec;

/* Starts blushd and waits for its port files. Fails the test case, with the
 * log's last lines, if blushd exits first or the time runs out. The child
 * is killed when the test case ends, even by its timeout. */
void test_blushd_start_at(const char *file, int line, test_blushd *d, const test_blushd_spec *spec);
/* Variadic so that a compound literal spec may hold commas. */
#define test_blushd_start(d, ...) test_blushd_start_at(__FILE__, __LINE__, (d), __VA_ARGS__)
/* Sends sig and waits up to timeout_ms for the exit, then SIGKILL. Returns
 * the exit status, -1 if a signal ended it, -2 if it had to be killed, -3 if
 * nothing was running. */
int test_blushd_stop(test_blushd *d, int sig, int timeout_ms);

#define ASSERT(c) do { if (!(c)) test_fail_at(__FILE__, __LINE__, "assertion failed: %s", #c); } while (0)
#define ASSERT_TRUE(c) ASSERT(c)
#define ASSERT_EQ_INT(a, b) do { long long _a = (long long)(a), _b = (long long)(b); \
    if (_a != _b) test_fail_at(__FILE__, __LINE__, "%s == %s: %lld != %lld", #a, #b, _a, _b); } while (0)
#define ASSERT_NE_INT(a, b) do { long long _a = (long long)(a), _b = (long long)(b); \
    if (_a == _b) test_fail_at(__FILE__, __LINE__, "%s != %s: both %lld", #a, #b, _a); } while (0)
#define ASSERT_LT(a, b) do { double _a = (double)(a), _b = (double)(b); \
    if (!(_a < _b)) test_fail_at(__FILE__, __LINE__, "%s < %s: %.9g >= %.9g", #a, #b, _a, _b); } while (0)
#define ASSERT_LE(a, b) do { double _a = (double)(a), _b = (double)(b); \
    if (!(_a <= _b)) test_fail_at(__FILE__, __LINE__, "%s <= %s: %.9g > %.9g", #a, #b, _a, _b); } while (0)
#define ASSERT_GT(a, b) ASSERT_LT(b, a)
#define ASSERT_GE(a, b) ASSERT_LE(b, a)
#define ASSERT_NEAR(a, b, tol) do { double _a = (double)(a), _b = (double)(b), _t = (double)(tol); \
    if (!(fabs(_a - _b) <= _t)) test_fail_at(__FILE__, __LINE__, "%s ~ %s: %.9g vs %.9g (diff %.3g > %.3g)", \
        #a, #b, _a, _b, fabs(_a - _b), _t); } while (0)
#define ASSERT_STR_EQ(a, b) do { const char *_a = (a), *_b = (b); \
    if (strcmp(_a, _b) != 0) test_fail_at(__FILE__, __LINE__, "%s == %s: \"%s\" != \"%s\"", #a, #b, _a, _b); } while (0)
#define ASSERT_STR_CONTAINS(hay, needle) do { const char *_h = (hay), *_n = (needle); \
    if (!strstr(_h, _n)) test_fail_at(__FILE__, __LINE__, "\"%s\" does not contain \"%s\"", _h, _n); } while (0)
#define ASSERT_OK(expr) do { int _rc = (expr); \
    if (_rc < 0) test_fail_at(__FILE__, __LINE__, "%s failed: %d", #expr, _rc); } while (0)

#endif
