/* The limits table (server/srv_limits.h SRV_LIMITS_MAP) against what is
 * generated from it and what docs/SERVER.md says.
 *
 * `test_server_limits --print` writes the Markdown table, for pasting
 * between the markers in docs/SERVER.md after a change to the table. */
#include <limits.h>

#include "srv_limits.h"
#include "test.h"

#define DOC_BEGIN "<!-- limits:begin (generated: test_server_limits --print) -->\n"
#define DOC_END "<!-- limits:end -->\n"

static char *read_all(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, n = 0;
    char *s = malloc(cap);
    size_t k;
    while (s && (k = fread(s + n, 1, cap - n - 1, f)) > 0) {
        n += k;
        if (n + 1 == cap) {
            char *t = realloc(s, cap *= 2);
            if (!t) { free(s); s = NULL; }
            else s = t;
        }
    }
    fclose(f);
    if (s) s[n] = 0;
    return s;
}

static void test_docs_table_matches(void)
{
    char path[4096];
    char *doc = read_all(test_source_path("docs/SERVER.md", path, sizeof path));
    ASSERT(doc != NULL);
    char *b = strstr(doc, DOC_BEGIN);
    ASSERT(b != NULL);
    b += strlen(DOC_BEGIN);
    char *e = strstr(b, DOC_END);
    ASSERT(e != NULL);
    *e = 0;
    size_t need = srv_limits_markdown(NULL, 0);
    char *want = malloc(need + 1);
    ASSERT(want != NULL);
    ASSERT_EQ_INT(srv_limits_markdown(want, need + 1), need);
    if (strcmp(b, want) != 0)
        fprintf(stderr, "docs/SERVER.md's limits table differs; regenerate with test_server_limits --print\n");
    ASSERT_STR_EQ(b, want);
    free(want);
    free(doc);
}

/* Every default lies in its own range, and setting it by name gives the
 * same struct as the defaults; one past either end is refused. */
static void test_defaults_in_range_and_settable(void)
{
    srv_limits def, l;
    srv_limits_default(&def);
    int options = 0, fixed = 0;
    for (int i = 0; i < srv_limit_noptions; i++) {
        const srv_limit_option *o = &srv_limit_options[i];
        ASSERT(o->name && o->help && o->reason && o->reason[0]);
        ASSERT_LE(o->lo, o->def);
        ASSERT_LE(o->def, o->hi);
        char v[64];
        if (o->kind == SRV_LIMIT_FIXED) {
            fixed++;
            ASSERT_EQ_INT(srv_limits_set(&l, o->name, "1"), SRV_ENOTFOUND);
            continue;
        }
        options++;
        srv_limits_default(&l);
        snprintf(v, sizeof v, "%.0f", o->def);
        ASSERT_EQ_INT(srv_limits_set(&l, o->name, v), 0);
        ASSERT(memcmp(&l, &def, sizeof l) == 0);
        snprintf(v, sizeof v, "%.0f", o->lo - 1);
        ASSERT_EQ_INT(srv_limits_set(&l, o->name, v), SRV_EUSAGE);
        snprintf(v, sizeof v, "%.0f", o->hi + 1);
        ASSERT_EQ_INT(srv_limits_set(&l, o->name, v), SRV_EUSAGE);
        ASSERT_EQ_INT(srv_limits_set(&l, o->name, "1.5"), SRV_EUSAGE);
        /* A value inside the range lands in the field the row names. */
        srv_limits_default(&l);
        snprintf(v, sizeof v, "%.0f", o->lo);
        ASSERT_EQ_INT(srv_limits_set(&l, o->name, v), 0);
        const char *p = (const char *)&l + o->offset;
        double got = o->kind == SRV_LIMIT_INT ? *(const int *)p
                   : o->kind == SRV_LIMIT_U32 ? *(const uint32_t *)p : (double)*(const size_t *)p;
        ASSERT_NEAR(got, o->lo, 0);
    }
    ASSERT_EQ_INT(srv_limits_set(&l, "no-such-limit", "1"), SRV_ENOTFOUND);
    ASSERT_GE(options, 26);
    ASSERT_GE(fixed, 5);
}

/* The constants of fixed rows are the table's defaults. */
static void test_fixed_constants(void)
{
    ASSERT_EQ_INT(SRV_LISTEN_BACKLOG, 128);
    ASSERT_EQ_INT(SRV_TOKEN_MIN_LEN, 8);
    for (int i = 0; i < srv_limit_noptions; i++) {
        const srv_limit_option *o = &srv_limit_options[i];
        if (!strcmp(o->name, "read-chunk")) ASSERT_NEAR(o->def, SRV_READ_CHUNK, 0);
        if (!strcmp(o->name, "metrics-head-max")) ASSERT_NEAR(o->def, SRV_METRICS_HEAD_MAX, 0);
    }
}

/* --help lists every option with the default in parentheses, and only
 * options. */
static void test_help_lists_options(void)
{
    size_t need = srv_limits_help(NULL, 0);
    char *h = malloc(need + 1);
    ASSERT(h != NULL);
    srv_limits_help(h, need + 1);
    ASSERT_STR_CONTAINS(h, "  --max-connections      connections at once (256)\n");
    ASSERT_STR_CONTAINS(h, "  --max-payload          bytes of a client message after HELLO (67112960)\n");
    ASSERT(strstr(h, "listen-backlog") == NULL);
    char small[16];
    ASSERT_EQ_INT(srv_limits_help(small, sizeof small), need);
    ASSERT_EQ_INT(strlen(small), sizeof small - 1);
    free(h);
}

static const test_case cases[] = {
    TEST(test_docs_table_matches),
    TEST(test_defaults_in_range_and_settable),
    TEST(test_fixed_constants),
    TEST(test_help_lists_options),
    { 0 },
};

int main(int argc, char **argv)
{
    if (argc == 2 && !strcmp(argv[1], "--print")) {
        size_t need = srv_limits_markdown(NULL, 0);
        char *t = malloc(need + 1);
        if (!t) return 1;
        srv_limits_markdown(t, need + 1);
        fputs(t, stdout);
        free(t);
        return 0;
    }
    return test_main(cases, argc, argv);
}
