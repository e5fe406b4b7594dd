/* The timeline CSV parser (client/src/timeline.c): values, sampling and
 * the exact error messages, plus every prefix of a valid file placed
 * against an unreadable page. */
#include <sys/mman.h>
#include <unistd.h>

#include "blush_client.h"
#include "rig.h"
#include "test.h"

static blush_client_timeline *parse_ok(const char *text)
{
    blush_client_timeline *tl = NULL;
    blush_client_error err = { 0 };
    int rc = blush_client_timeline_parse(text, strlen(text), "timeline.csv", &tl, &err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "parse failed: %s", err.msg);
    ASSERT(tl != NULL);
    return tl;
}

static void expect_error(const char *text, int code, const char *msg)
{
    blush_client_timeline *tl = (blush_client_timeline *)1;
    blush_client_error err = { 0 };
    int rc = blush_client_timeline_parse(text, strlen(text), "timeline.csv", &tl, &err);
    ASSERT_EQ_INT(rc, code);
    ASSERT(tl == NULL);
    ASSERT_STR_EQ(err.msg, msg);
}

static void test_basic(void)
{
    blush_client_timeline *tl = parse_ok("t,happiness,anger,global_scale\n0,0,0,1\n2,1,0,1\n4,0,0.8,1.27\n");
    ASSERT_EQ_INT(tl->nbases, 2);
    ASSERT_STR_EQ(tl->names[0], "happiness");
    ASSERT_STR_EQ(tl->names[1], "anger");
    ASSERT_EQ_INT(tl->has_scale, 1);
    ASSERT_EQ_INT(tl->nrows, 3);
    ASSERT_NEAR(tl->t[2], 4.0, 0);
    ASSERT_NEAR(tl->w[2 * 2 + 1], 0.8f, 0);
    ASSERT_NEAR(tl->scale[2], 1.27f, 0);
    ASSERT_NEAR(blush_client_timeline_duration(tl), 4.0, 0);
    blush_client_timeline_free(tl);
}

static void test_sample(void)
{
    blush_client_timeline *tl = parse_ok("t,happiness,anger,global_scale\n1,0,0,1\n2,1,0,1\n4,0,0.8,1.4\n");
    blush_client_state st;
    blush_client_timeline_sample(tl, 0.0, &st); /* before the first row: the first row */
    ASSERT_EQ_INT(st.n, 2);
    ASSERT_STR_EQ(st.names[1], "anger");
    ASSERT_NEAR(st.weights[0], 0, 0);
    ASSERT_NEAR(st.global_scale, 1, 0);
    blush_client_timeline_sample(tl, 1.5, &st);
    ASSERT_NEAR(st.weights[0], 0.5, 1e-6);
    ASSERT_NEAR(st.weights[1], 0, 0);
    blush_client_timeline_sample(tl, 2.0, &st); /* exactly on a key */
    ASSERT_NEAR(st.weights[0], 1, 0);
    blush_client_timeline_sample(tl, 3.0, &st);
    ASSERT_NEAR(st.weights[0], 0.5, 1e-6);
    ASSERT_NEAR(st.weights[1], 0.4, 1e-6);
    ASSERT_NEAR(st.global_scale, 1.2, 1e-6);
    blush_client_timeline_sample(tl, 99.0, &st); /* after the last: the last */
    ASSERT_NEAR(st.weights[1], 0.8f, 0);
    ASSERT_NEAR(st.global_scale, 1.4f, 0);
    blush_client_timeline_free(tl);
}

static void test_no_scale_column(void)
{
    blush_client_timeline *tl = parse_ok("t,fear\n0,0.5\n");
    ASSERT_EQ_INT(tl->has_scale, 0);
    blush_client_state st;
    blush_client_timeline_sample(tl, 0.3, &st);
    ASSERT_NEAR(st.global_scale, 1, 0);
    ASSERT_NEAR(st.weights[0], 0.5, 0);
    blush_client_timeline_free(tl);
}

static void test_lexical(void)
{
    /* CRLF, blanks around fields, comments, empty lines, no final newline. */
    blush_client_timeline *tl =
        parse_ok("# demo\r\n\r\n t , fear ,\tanger\r\n  # a comment\r\n0, 0.25 ,1e-1\r\n\n1.5,1,+0.5");
    ASSERT_EQ_INT(tl->nrows, 2);
    ASSERT_STR_EQ(tl->names[0], "fear");
    ASSERT_NEAR(tl->w[1], 0.1f, 0);
    ASSERT_NEAR(tl->t[1], 1.5, 0);
    ASSERT_NEAR(tl->w[3], 0.5f, 0);
    blush_client_timeline_free(tl);
}

static void test_errors(void)
{
    expect_error("t,anger\n0,0\n1,0.5\n2,0.9\n3,1.7\n", BLUSH_CLIENT_ERANGE,
                 "timeline.csv:5: column \"anger\": value 1.7 outside [0, 1]");
    expect_error("t,anger\n0,-0.1\n", BLUSH_CLIENT_ERANGE,
                 "timeline.csv:2: column \"anger\": value -0.1 outside [0, 1]");
    expect_error("t,anger,global_scale\n0,0,4.5\n", BLUSH_CLIENT_ERANGE,
                 "timeline.csv:2: column \"global_scale\": value 4.5 outside [0, 4]");
    expect_error("t,anger\n0,0\n2,0\n1.5,0\n", BLUSH_CLIENT_ERANGE,
                 "timeline.csv:4: column \"t\": value 1.5 is not after 2 (line 3)");
    expect_error("t,anger\n0,0\n0,0\n", BLUSH_CLIENT_ERANGE,
                 "timeline.csv:3: column \"t\": value 0 is not after 0 (line 2)");
    expect_error("t,anger\n-1,0\n", BLUSH_CLIENT_ERANGE, "timeline.csv:2: column \"t\": value -1 is negative");
    expect_error("t,anger\n0,nan\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:2: column \"anger\": \"nan\" is not a number");
    expect_error("t,anger\n0,inf\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:2: column \"anger\": \"inf\" is not a number");
    expect_error("t,anger\n0,0x1p-1\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:2: column \"anger\": \"0x1p-1\" is not a number");
    expect_error("t,anger\n0,1e999\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:2: column \"anger\": \"1e999\" is out of range");
    expect_error("t,anger\n0,\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:2: column \"anger\": \"\" is empty");
    expect_error("t,anger\n0,0.5.5\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:2: column \"anger\": \"0.5.5\" is not a number");
    expect_error("t,anger\n0,0,1\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:2: 3 fields, the header (line 1) has 2");
    expect_error("t,anger,fear\n0,0\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:2: 2 fields, the header (line 1) has 3");
    expect_error("time,anger\n0,0\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:1: column 1: header must start with \"t\", not \"time\"");
    expect_error("t,Anger\n0,0\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:1: column 2: \"Anger\" is neither a basis name ([a-z0-9_]{1,31}) nor global_scale");
    expect_error("t,anger,fear,anger\n0,0,0,0\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:1: column 4: \"anger\" appears twice");
    expect_error("t,\"anger\"\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:1: column 2: \"\"anger\"\" is neither a basis name ([a-z0-9_]{1,31}) nor global_scale");
    expect_error("t,anger\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:1: no data rows after the header");
    expect_error("# only a comment\n\n", BLUSH_CLIENT_EFORMAT, "timeline.csv: no header row (expected \"t,...\")");
    expect_error("", BLUSH_CLIENT_EFORMAT, "timeline.csv: no header row (expected \"t,...\")");
    /* Control bytes are never echoed raw. */
    expect_error("t,anger\n0,\x01\x1b[2J\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:2: column \"anger\": \"??[2J\" is not a number");
    /* A NUL inside a number must not end it early. */
    blush_client_timeline *tl = (blush_client_timeline *)1;
    blush_client_error err;
    static const char nul[] = "t,anger\n0,0.5\0009\n";
    ASSERT_EQ_INT(blush_client_timeline_parse(nul, sizeof nul - 1, NULL, &tl, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT_STR_EQ(err.msg, "timeline:2: column \"anger\": \"0.5?9\" is not a number");
}

static void test_column_limits(void)
{
    char buf[8192];
    size_t o = (size_t)snprintf(buf, sizeof buf, "t");
    for (int i = 0; i < BLUSH_CLIENT_MAX_BASES; i++) o += (size_t)snprintf(buf + o, sizeof buf - o, ",b%d", i);
    o += (size_t)snprintf(buf + o, sizeof buf - o, ",global_scale\n0");
    for (int i = 0; i <= BLUSH_CLIENT_MAX_BASES; i++) o += (size_t)snprintf(buf + o, sizeof buf - o, ",1");
    snprintf(buf + o, sizeof buf - o, "\n");
    blush_client_timeline *tl = parse_ok(buf);
    ASSERT_EQ_INT(tl->nbases, BLUSH_CLIENT_MAX_BASES);
    blush_client_timeline_free(tl);

    o = (size_t)snprintf(buf, sizeof buf, "t");
    for (int i = 0; i <= BLUSH_CLIENT_MAX_BASES; i++) o += (size_t)snprintf(buf + o, sizeof buf - o, ",b%d", i);
    snprintf(buf + o, sizeof buf - o, "\n0\n");
    expect_error(buf, BLUSH_CLIENT_ERANGE, "timeline.csv:1: more than 64 basis columns");
    /* A name of 32 characters is one too long. */
    expect_error("t,abcdefghijabcdefghijabcdefghijab\n0,0\n", BLUSH_CLIENT_EFORMAT,
                 "timeline.csv:1: column 2: \"abcdefghijabcdefghijabcdefghijab\" is neither a basis name "
                 "([a-z0-9_]{1,31}) nor global_scale");
}

static void test_many_rows(void)
{
    /* More rows than the first allocation, to exercise growth. */
    size_t cap = 1 << 20, o = 0;
    char *buf = malloc(cap);
    ASSERT(buf);
    o += (size_t)snprintf(buf + o, cap - o, "t,happiness\n");
    for (int i = 0; i < 5000; i++) o += (size_t)snprintf(buf + o, cap - o, "%d,%g\n", i, (i % 11) / 10.0);
    blush_client_timeline *tl = NULL;
    blush_client_error err;
    ASSERT_OK(blush_client_timeline_parse(buf, o, "big", &tl, &err));
    ASSERT_EQ_INT(tl->nrows, 5000);
    ASSERT_NEAR(tl->w[4999], (4999 % 11) / 10.0, 1e-6);
    blush_client_state st;
    blush_client_timeline_sample(tl, 4998.5, &st);
    ASSERT_NEAR(st.weights[0], ((4998 % 11) / 10.0 + (4999 % 11) / 10.0) / 2, 1e-6);
    blush_client_timeline_free(tl);
    free(buf);
}

/* Every prefix of a valid file, ending right at an unreadable page: each
 * either parses or fails cleanly, and nothing reads past its end. */
static void test_prefixes_at_guard_page(void)
{
    static const char text[] = "# x\r\nt, happiness ,anger,global_scale\r\n0,0,0,1\r\n1.5,1,0,1.1\r\n3,0,0.75,1.27\n";
    size_t n = sizeof text - 1;
    long page = sysconf(_SC_PAGESIZE);
    uint8_t *mem = mmap(NULL, (size_t)page * 2, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    ASSERT(mem != MAP_FAILED);
    ASSERT_OK(mprotect(mem + page, (size_t)page, PROT_NONE));
    int ok = 0;
    for (size_t k = 0; k <= n; k++) {
        char *p = (char *)mem + page - k;
        memcpy(p, text, k);
        blush_client_timeline *tl = NULL;
        blush_client_error err;
        int rc = blush_client_timeline_parse(p, k, "p", &tl, &err);
        if (rc == 0) {
            ok++;
            ASSERT(tl->nrows >= 1);
            blush_client_timeline_free(tl);
        } else {
            ASSERT(tl == NULL);
            ASSERT(err.msg[0] == 'p');
        }
    }
    ASSERT_GT(ok, 10); /* every prefix past the first data row's end */
    munmap(mem, (size_t)page * 2);
}

static void test_load_file(void)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/tl.csv", test_tmpdir());
    FILE *f = fopen(path, "w");
    ASSERT(f);
    fputs("t,fear\n0,0\n1,2\n", f);
    fclose(f);
    blush_client_timeline *tl = NULL;
    blush_client_error err;
    ASSERT_EQ_INT(blush_client_timeline_load(path, &tl, &err), BLUSH_CLIENT_ERANGE);
    char want[1200];
    snprintf(want, sizeof want, "%s:3: column \"fear\": value 2 outside [0, 1]", path);
    ASSERT_STR_EQ(err.msg, want);
    ASSERT_EQ_INT(blush_client_timeline_load("/nonexistent/x.csv", &tl, &err), BLUSH_CLIENT_EIO);
    ASSERT_STR_CONTAINS(err.msg, "/nonexistent/x.csv");
}

static void test_bundled_demo(void)
{
    char path[1024];
    test_source_path("data/timelines/demo.csv", path, sizeof path);
    blush_client_timeline *tl = NULL;
    blush_client_error err;
    int rc = blush_client_timeline_load(path, &tl, &err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    const char *want[] = { "happiness", "anger", "fear", "exercise" };
    for (int i = 0; i < 4; i++) {
        int found = 0;
        for (int j = 0; j < tl->nbases; j++) found |= !strcmp(tl->names[j], want[i]);
        if (!found) test_fail_at(__FILE__, __LINE__, "demo.csv lacks column %s", want[i]);
    }
    ASSERT_GT(blush_client_timeline_duration(tl), 5);
    blush_client_timeline_free(tl);
}

/* NAME=W is read by one parser (rig.h rig_weight_parse) in `blush-client
 * set` (blush_client_state_parse) and `blush eval --set`
 * (rig_state_parse_assignment): the same refusals in the same words, and
 * the timeline's numbers through the same decimal reader. */
static void test_weight_text_one_reader(void)
{
    static const struct { const char *first, *second, *msg; } cases[] = {
        { "anger=0.5", "anger=0.7", "basis \"anger\" is given twice" },
        { "anger=0.5", "fear=0x1p-1", "\"fear=0x1p-1\": weight \"0x1p-1\" is not a number" },
        { "anger=0.5", "fear=inf", "\"fear=inf\": weight \"inf\" is not a number" },
        { "anger=0.5", "fear= 0.5", "\"fear= 0.5\": weight \" 0.5\" is not a number" },
        { "anger=0.5", "fear=", "\"fear=\": weight \"\" is empty" },
        { "anger=0.5", "fear=1.5", "weight of \"fear\" is 1.5; weights must be finite and in [0, 1]" },
        { "anger=0.5", "Fear=0.5", "\"Fear=0.5\": basis name \"Fear\" is not [a-z0-9_]{1,31}" },
        { "anger=0.5", "=0.5", "\"=0.5\" is not NAME=WEIGHT" },
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        blush_client_state cs;
        blush_client_state_init(&cs);
        blush_client_error ce = { 0 };
        ASSERT_OK(blush_client_state_parse(&cs, cases[i].first, &ce));
        ASSERT(blush_client_state_parse(&cs, cases[i].second, &ce) < 0);
        ASSERT_STR_EQ(ce.msg, cases[i].msg);
        ASSERT_EQ_INT(cs.n, 1); /* nothing stored by the refusal */
        ASSERT(cs.weights[0] == 0.5f);
        rig_state rs;
        rig_state_init(&rs);
        rig_error re = { 0 };
        ASSERT_OK(rig_state_parse_assignment(&rs, cases[i].first, &re));
        ASSERT(rig_state_parse_assignment(&rs, cases[i].second, &re) < 0);
        ASSERT_STR_EQ(re.msg, cases[i].msg);
    }
    blush_client_state cs;
    blush_client_state_init(&cs);
    ASSERT_OK(blush_client_state_parse(&cs, "anger=1e-1", NULL));
    ASSERT(cs.weights[0] == 0.1f);
    /* The timeline refuses a hex weight with the same reason. */
    expect_error("t,anger\n0,0x1p-1\n", BLUSH_CLIENT_EFORMAT, "timeline.csv:2: column \"anger\": \"0x1p-1\" is not a number");
}

static const test_case cases[] = {
    TEST(test_weight_text_one_reader),
    TEST(test_basic),
    TEST(test_sample),
    TEST(test_no_scale_column),
    TEST(test_lexical),
    TEST(test_errors),
    TEST(test_column_limits),
    TEST(test_many_rows),
    TEST(test_prefixes_at_guard_page),
    TEST(test_load_file),
    TEST(test_bundled_demo),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
