/* The one Live Link Face take parser (take/): what a take may hold, the
 * renderer's view of it (face_arkit_take_load: curves and times, state
 * columns dropped) and the client's (blush_client_take_*: the same struct,
 * the client's error codes), and every refusal naming name, line, field. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "blush_client.h"
#include "face.h"
#include "take.h"
#include "test.h"

static const char TAKE[] =
    "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,MouthSmileLeft,HeadYaw,state_happiness\r\n"
    "01:02:03:00.000,61,0,0,0,0,0\r\n"
    "\r\n"
    "01:02:03:30.500,61, 0.5 ,0.25,1,-0.5,0.25\r\n";

static void test_parse(void)
{
    take_data *t = NULL;
    char err[512];
    ASSERT(take_detect(TAKE, sizeof TAKE - 1));
    ASSERT(!take_detect("Time", 4));
    ASSERT_OK(take_parse(TAKE, sizeof TAKE - 1, "a.csv", 60, &t, err, sizeof err));
    ASSERT_EQ_INT(t->nrows, 2);
    ASSERT_NEAR(t->t[0], 0, 0);
    ASSERT_NEAR(t->t[1], 30.5 / 60, 1e-9);
    ASSERT_NEAR(t->curves[1][0], 0.5, 0);    /* blanks around a field are trimmed */
    ASSERT_NEAR(t->curves[1][17], 0.25, 0);
    ASSERT_NEAR(t->curves[1][52], -0.5, 0);
    ASSERT_NEAR(t->curves[1][24], 0, 0);     /* no column: 0 */
    ASSERT_EQ_INT(t->nstate, 1);
    ASSERT_STR_EQ(t->state_names[0], "happiness");
    ASSERT_NEAR(t->state[1], 0.25, 0);
    take_free(t);
}

/* The renderer reads a file through the same parser: the curves, the
 * times from the first row; state columns are no refusal. */
static void test_face_view(void)
{
    char path[1024], msg[512];
    snprintf(path, sizeof path, "%s/take.csv", test_tmpdir());
    test_write_file(path, TAKE, sizeof TAKE - 1);
    face_arkit_take rt;
    ASSERT_EQ_INT(face_arkit_take_load(path, 60, &rt, msg, sizeof msg), 2);
    ASSERT_NEAR(rt.curves[1][17], 0.25, 0);
    ASSERT_NEAR(rt.curves[1][52], -0.5, 0);
    ASSERT_NEAR(rt.t[1] - rt.t[0], 30.5 / 60, 1e-9);
    face_arkit_take_free(&rt);
    const char range[] = "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61,2\n";
    test_write_file(path, range, sizeof range - 1);
    ASSERT_EQ_INT(face_arkit_take_load(path, 60, &rt, msg, sizeof msg), RIG_ERANGE);
    ASSERT_STR_CONTAINS(msg, "take.csv:2: field 3, jawOpen = \"2\" is not a number in [0, 1]");
    ASSERT(rt.curves == NULL && rt.n == 0);
    snprintf(path, sizeof path, "%s/no-such-take.csv", test_tmpdir());
    ASSERT_EQ_INT(face_arkit_take_load(path, 60, &rt, msg, sizeof msg), RIG_EIO);
    ASSERT_STR_CONTAINS(msg, "no-such-take.csv");
}

/* The client's names: the same rows, its own codes. */
static void test_client_view(void)
{
    blush_client_take *t = NULL;
    blush_client_error err;
    ASSERT_OK(blush_client_take_parse(TAKE, sizeof TAKE - 1, "a.csv", 60, &t, &err));
    ASSERT_EQ_INT(t->nrows, 2);
    blush_client_take_free(t);
    const char bad[] = "Timecode,BlendShapeCount,JawGrin\n";
    ASSERT_EQ_INT(blush_client_take_parse(bad, sizeof bad - 1, "b.csv", 60, &t, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT_EQ_INT(err.code, BLUSH_CLIENT_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "b.csv:1: column 3, \"JawGrin\" is not an ARKit curve");
    const char range[] = "Timecode,BlendShapeCount,HeadYaw\n00:00:00:00,61,4\n";
    ASSERT_EQ_INT(blush_client_take_parse(range, sizeof range - 1, "c.csv", 60, &t, &err), BLUSH_CLIENT_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "c.csv:2: field 3, headYaw = \"4\" is not a number in [-pi, pi]");
}

static void test_refusals(void)
{
    struct { const char *text, *want; int code; } bad[] = {
        { "", "x.csv: empty file", TAKE_EFORMAT },
        { "Time,BlendShapeCount,JawOpen\n", "x.csv:1: not a Live Link Face take: column 1 is \"Time\"", TAKE_EFORMAT },
        { "Timecode,Count,JawOpen\n", "x.csv:1: column 2 is \"Count\", not BlendShapeCount", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount\n", "x.csv:1: no curve columns", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen,JawOpen\n", "x.csv:1: column 4, curve \"JawOpen\" appears twice", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n", "x.csv: no rows after the header", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00,61,0.5\n", "x.csv:2: field 1, timecode \"00:00:00\"", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:75,61,0.5\n", "x.csv:2: field 1, timecode \"00:00:00:75\"", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:01:00,61,0.5\n\n00:00:00:00,61,0.5\n", "x.csv:4: field 1, timecode \"00:00:00:00\" goes back in time", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61\n", "x.csv:2: 2 fields, the header has 3", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61,0.5,1\n", "x.csv:2: more fields than the header's 3", TAKE_EFORMAT },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61,nan\n", "x.csv:2: field 3, jawOpen = \"nan\" is not a number in [0, 1]", TAKE_ERANGE },
        { "Timecode,BlendShapeCount,JawOpen,state_anger\n00:00:00:00,61,0.5,x\n", "x.csv:2: field 4, state_anger = \"x\" is not a number", TAKE_ERANGE },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        take_data *t = (take_data *)1;
        char err[512] = "";
        int rc = take_parse(bad[i].text, strlen(bad[i].text), "x.csv", 60, &t, err, sizeof err);
        if (rc != bad[i].code) test_fail_at(__FILE__, __LINE__, "case %zu: rc %d, want %d (%s)", i, rc, bad[i].code, err);
        ASSERT(t == NULL);
        ASSERT_STR_CONTAINS(err, bad[i].want);
    }
    take_data *t = NULL;
    char err[256];
    ASSERT_EQ_INT(take_parse("Timecode,", 9, "y", 0, &t, err, sizeof err), TAKE_ERANGE);
    ASSERT_STR_CONTAINS(err, "frame rate 0");
}

static const test_case cases[] = {
    TEST(test_parse),
    TEST(test_face_view),
    TEST(test_client_view),
    TEST(test_refusals),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
