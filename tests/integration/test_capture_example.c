/* docs/CAPTURE.md's worked example, run as the document shows it (the
 * block between its capture-example markers) at SIZE 64 on port 0, from
 * the repository's portrait, then checked: the capture found and fitted the
 * face and covered the tile, infer reads the evaluated state back, the
 * server lists the upload with the source's bases and stored it byte for
 * byte as `blush transfer` writes. */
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
    snprintf(cmd, sizeof cmd, "grep -c '^blush capture' '%s'", at("example.sh"));
    run_ok(cmd, out, sizeof out);
    ASSERT_STR_CONTAINS(out, "1");
    char data[1024];
    test_source_path("data", data, sizeof data);
    /* PORT=0: blushd binds a free port and the script reads it back from
     * its port file (a port picked here could be taken before blushd binds it). */
    snprintf(cmd, sizeof cmd, "cd '%s' && PATH='%s':\"$PATH\" SIZE=64 PORT=0 DATA='%s' bash -e example.sh 2>&1", dir,
             bin, data);
    run_ok(cmd, out, sizeof out);
    ASSERT_STR_CONTAINS(out, "uploaded actor: 64x64, basis of demo (alcohol,anger,disgust,exercise,fear,happiness,sadness,"
                             "surprise), melanin of actor_neutral.exr");
    ASSERT_STR_CONTAINS(out, "\nactor 64x64 alcohol,anger,");
    /* infer read the evaluated state back off the map. */
    ASSERT_STR_CONTAINS(out, "colour     anger=0.700  global_scale=1.200");
    /* The capture found the face, fitted it and covered the tile. */
    snprintf(cmd, sizeof cmd, "cat '%s'", at("actor_capture.json"));
    run_ok(cmd, out, sizeof out);
    const char *p = strstr(out, "\"reprojection_rms_px\":"), *q = strstr(out, "\"coverage\":");
    ASSERT(p && q);
    double rms = atof(p + strlen("\"reprojection_rms_px\":")), cov = atof(q + strlen("\"coverage\":"));
    printf("  capture: reprojection %.2f px rms, coverage %.1f %%\n", rms, 100 * cov);
    ASSERT_LT(rms, 6.0);
    ASSERT(cov >= 0.30);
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
