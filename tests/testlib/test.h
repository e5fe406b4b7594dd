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
/* A TCP port on 127.0.0.1 that was free a moment ago. */
int test_free_port(void);
/* Runs a shell command, returns its exit status (or -1), output to a file. */
int test_run_cmd(const char *cmd, char *out, size_t outlen);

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
