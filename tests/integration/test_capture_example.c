/* docs/CAPTURE.md's worked example, run as the document shows it (the
 * block between its capture-example markers) at SIZE 64 on port 0,
 * then checked against the synthetic actor the "photos" were made from:
 * the unmixed neutral maps are the actor's own, the subject built from the
 * photos evaluates like the actor's, the server lists the upload with the
 * source's bases and stored it byte for byte as `blush transfer` writes. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rig.h"
#include "test.h"

static char dir[1024];

static const char *at(const char *name)
{
    static char buf[8][1200];
    static int k;
    k = (k + 1) % 8;
    snprintf(buf[k], sizeof buf[k], "%s/%s", dir, name);
    return buf[k];
}

static double mean_abs_diff(const char *a, const char *b, const char *channel)
{
    rig_map x = { 0 }, y = { 0 };
    rig_error err;
    if (rig_map_read(a, channel, 0, 0, &x, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    if (rig_map_read(b, channel, 0, 0, &y, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    ASSERT_EQ_INT(x.width, y.width);
    ASSERT_EQ_INT(x.height, y.height);
    double s = 0;
    size_t n = (size_t)x.width * x.height;
    for (size_t i = 0; i < n; i++) s += fabs((double)x.data[i] - y.data[i]);
    rig_map_free(&x);
    rig_map_free(&y);
    return s / (double)n;
}

static void run_ok(const char *cmd, char *out, size_t len)
{
    int rc = test_run_cmd(cmd, out, len);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "%s exited %d:\n%s", cmd, rc, out);
}

static void test_capture_example_runs_and_checks_out(void)
{
    char src[1024], bin[1024], cmd[8192];
    static char out[65536];
    snprintf(dir, sizeof dir, "%s", test_tmpdir());
    test_source_path("docs/CAPTURE.md", src, sizeof src);
    test_bin_path("blush", bin, sizeof bin);
    char *slash = strrchr(bin, '/');
    ASSERT(slash != NULL);
    *slash = 0;
    /* The fenced block between the markers, without the fences. */
    snprintf(cmd, sizeof cmd,
             "sed -n '/<!-- capture-example:begin -->/,/<!-- capture-example:end -->/p' '%s' | grep -v '^<!--' | grep -v '^```' > '%s'",
             src, at("example.sh"));
    run_ok(cmd, out, sizeof out);
    snprintf(cmd, sizeof cmd, "grep -c 'blush unmix' '%s'", at("example.sh"));
    run_ok(cmd, out, sizeof out);
    ASSERT_STR_CONTAINS(out, "2");
    /* PORT=0: blushd binds a free port and the script reads it back from
     * its port file (a port picked here could be taken before blushd binds it). */
    snprintf(cmd, sizeof cmd, "cd '%s' && PATH='%s':\"$PATH\" SIZE=64 PORT=0 bash -e example.sh 2>&1", dir, bin);
    run_ok(cmd, out, sizeof out);
    ASSERT_STR_CONTAINS(out, "uploaded actor: 64x64, basis of demo (alcohol,anger,disgust,exercise,fear,happiness,sadness,"
                             "surprise), melanin of actor_neutral.exr");
    ASSERT_STR_CONTAINS(out, "\nactor 64x64 alcohol,anger,");
    ASSERT_STR_CONTAINS(out, "bases       1\n    anger ");

    /* The photos' maps are the actor's own. */
    double dh = mean_abs_diff(at("actor_neutral.exr"), at("actor_truth/neutral.exr"), "hemoglobin");
    double dm = mean_abs_diff(at("actor_neutral.exr"), at("actor_truth/neutral.exr"), "melanin");
    printf("  unmixed neutral vs the actor's: hemoglobin %.2e, melanin %.2e (mean |diff|)\n", dh, dm);
    ASSERT_LT(dh, 1e-4);
    ASSERT_LT(dm, 1e-4);
    /* The subject built from the photos evaluates like the actor's own. */
    snprintf(cmd, sizeof cmd, "'%s/blush' eval '%s' --set anger=0.7 --out '%s' 2>&1", bin,
             at("actor_truth/subject.exr"), at("truth_anger07.exr"));
    run_ok(cmd, out, sizeof out);
    double da = mean_abs_diff(at("actor_anger07.exr"), at("truth_anger07.exr"), "hemoglobin");
    printf("  anger 0.7 of the built subject vs the actor's: %.2e (mean |diff|)\n", da);
    ASSERT_LT(da, 0.002);
    /* And the upload is what `blush transfer` writes. */
    snprintf(cmd, sizeof cmd,
             "'%s/blush' transfer '%s' --neutral '%s' --name actor --out '%s' >/dev/null 2>&1 && cmp '%s' '%s' 2>&1",
             bin, at("demo/subject.exr"), at("actor_neutral.exr"), at("actor_t.exr"), at("actor_t.exr"),
             at("subjects/actor.exr"));
    run_ok(cmd, out, sizeof out);
}

static const test_case cases[] = {
    TEST(test_capture_example_runs_and_checks_out),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
