/* server/subjects.h: the subject registry — sorted adds, replacing one of
 * the same name, whole-registry replace, lookup by (name, length), the
 * references rigs hold across a reload, and a rendered subject's last
 * release going through the GL lane's forget job. */
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <uv.h>

#include "subjects.h"
#include "test.h"

static rig_subject *named(const char *name)
{
    rig_subject *s = calloc(1, sizeof *s);
    if (!s) test_fail_at(__FILE__, __LINE__, "out of memory");
    snprintf(s->name, sizeof s->name, "%s", name);
    return s;
}

static const char *name_at(const srv_subjects *reg, int i) { return reg->items[i]->s->name; }

static void test_add_keeps_order_and_replaces(void)
{
    srv_subjects reg;
    srv_subjects_init(&reg, NULL, NULL);
    srv_subject_add(&reg, named("mia"));
    srv_subject_add(&reg, named("ann"));
    srv_subject_add(&reg, named("zoe"));
    srv_subject_add(&reg, named("bob"));
    ASSERT_EQ_INT(reg.n, 4);
    ASSERT_STR_EQ(name_at(&reg, 0), "ann");
    ASSERT_STR_EQ(name_at(&reg, 1), "bob");
    ASSERT_STR_EQ(name_at(&reg, 2), "mia");
    ASSERT_STR_EQ(name_at(&reg, 3), "zoe");
    /* A rig holds "bob"; an upload of a new "bob" takes its place in the
     * registry, and the rig's copy lives until the rig lets go. */
    srv_subject *old = srv_subject_find(&reg, "bob", 3);
    ASSERT(old != NULL);
    old->refs++;
    rig_subject *fresh = named("bob");
    srv_subject_add(&reg, fresh);
    ASSERT_EQ_INT(reg.n, 4);
    srv_subject *now = srv_subject_find(&reg, "bob", 3);
    ASSERT(now != NULL && now != old);
    ASSERT(now->s == fresh);
    ASSERT_EQ_INT(now->refs, 1);
    ASSERT_EQ_INT(old->refs, 1);
    ASSERT_STR_EQ(old->s->name, "bob");
    ASSERT(old->reg == &reg);
    srv_subject_release(old);
    srv_subjects_free(&reg);
    ASSERT_EQ_INT(reg.n, 0);
    ASSERT(reg.items == NULL);
}

static void test_find_is_exact(void)
{
    srv_subjects reg;
    srv_subjects_init(&reg, NULL, NULL);
    srv_subject_add(&reg, named("ann"));
    srv_subject_add(&reg, named("anna"));
    /* A wire string is (pointer, length), not NUL-terminated. */
    const char *buf = "annabel";
    ASSERT_STR_EQ(srv_subject_find(&reg, buf, 3)->s->name, "ann");
    ASSERT_STR_EQ(srv_subject_find(&reg, buf, 4)->s->name, "anna");
    ASSERT(srv_subject_find(&reg, buf, 2) == NULL);
    ASSERT(srv_subject_find(&reg, buf, 7) == NULL);
    ASSERT(srv_subject_find(&reg, "", 0) == NULL);
    srv_subjects_free(&reg);
}

static void test_replace_keeps_held_subjects(void)
{
    srv_subjects reg;
    srv_subjects_init(&reg, NULL, NULL);
    rig_subject *first[2] = { named("ann"), named("bob") };
    srv_subjects_replace(&reg, first, 2);
    ASSERT_EQ_INT(reg.n, 2);
    srv_subject *held = srv_subject_find(&reg, "ann", 3);
    held->refs++; /* a rig on it */
    rig_subject *second[3] = { named("bob"), named("cy"), named("dee") };
    srv_subjects_replace(&reg, second, 3);
    ASSERT_EQ_INT(reg.n, 3);
    ASSERT_STR_EQ(name_at(&reg, 0), "bob");
    ASSERT_STR_EQ(name_at(&reg, 2), "dee");
    ASSERT(srv_subject_find(&reg, "ann", 3) == NULL);
    ASSERT(reg.items[0]->s == second[0]);
    /* The rig's "ann" survived the reload with only its reference. */
    ASSERT_EQ_INT(held->refs, 1);
    ASSERT_STR_EQ(held->s->name, "ann");
    srv_subject_release(held);
    srv_subjects_replace(&reg, NULL, 0);
    ASSERT_EQ_INT(reg.n, 0);
    srv_subjects_free(&reg);
}

/* The forget work as the registry is given it: which thread ran it, and
 * the subject it was handed (freed here, as frame_work.c does). */
static atomic_int forgot;
static atomic_int forgot_lane;
static char forgot_name[64];

static void fake_forget(srv_job *job, srv_worker *w)
{
    srv_forget_job *j = (srv_forget_job *)job;
    snprintf(forgot_name, sizeof forgot_name, "%s", j->subject->name);
    rig_subject_free(j->subject);
    j->subject = NULL;
    atomic_store(&forgot_lane, w->lane);
    atomic_fetch_add(&forgot, 1);
}

static atomic_int gl_ran;
static void gl_work(srv_job *j, srv_worker *w) { (void)j; (void)w; atomic_store(&gl_ran, 1); }
static void gl_done(srv_job *j) { free(j); }
static void gl_cancelled(srv_job *j, const char *why) { (void)why; free(j); }

static void on_close(uv_handle_t *h) { (void)h; }

static void test_rendered_subject_goes_through_the_gl_lane(void)
{
    uv_loop_t loop;
    ASSERT_EQ_INT(uv_loop_init(&loop), 0);
    srv_jobs *js = calloc(1, sizeof *js);
    char err[256] = "";
    ASSERT_OK(srv_jobs_start(js, &loop, 1, 1, err, sizeof err));
    srv_subjects reg;
    srv_subjects_init(&reg, js, fake_forget);
    srv_subject_add(&reg, named("plain"));
    srv_subject_add(&reg, named("seen"));
    /* Not rendered: freed at once, the forget work never runs. */
    rig_subject *plain[1] = { named("other") };
    srv_subject *p = srv_subject_find(&reg, "plain", 5);
    ASSERT(!p->rendered);
    /* The GL lane starts with its first job, as a rendered frame's would. */
    srv_job *g = calloc(1, sizeof *g);
    srv_job_init(g, SRV_LANE_GL, gl_work, gl_done, gl_cancelled, NULL);
    g->keep_on_stop = 1; /* it must run even if the stop below comes first */
    srv_jobs_submit(js, g);
    ASSERT(srv_jobs_lane_on(js, SRV_LANE_GL));
    srv_subject_find(&reg, "seen", 4)->rendered = 1;
    srv_subjects_replace(&reg, plain, 1);
    ASSERT_EQ_INT(reg.n, 1);
    ASSERT_STR_EQ(name_at(&reg, 0), "other");
    srv_subjects_free(&reg);
    /* Stopping runs the forget job (keep_on_stop) and completes every job
     * before it returns: no waiting on the loop. "plain" went without a
     * job, "seen" through the GL lane, exactly once. */
    srv_jobs_stop(js);
    ASSERT(atomic_load(&gl_ran));
    ASSERT_EQ_INT(atomic_load(&forgot), 1);
    ASSERT_STR_EQ(forgot_name, "seen");
    ASSERT_EQ_INT(atomic_load(&forgot_lane), SRV_LANE_GL);
    uv_close((uv_handle_t *)&js->async, on_close);
    uv_run(&loop, UV_RUN_DEFAULT);
    ASSERT_EQ_INT(uv_loop_close(&loop), 0);
    free(js);
}

static const test_case cases[] = {
    TEST(test_add_keeps_order_and_replaces),
    TEST(test_find_is_exact),
    TEST(test_replace_keeps_held_subjects),
    TEST(test_rendered_subject_goes_through_the_gl_lane),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
