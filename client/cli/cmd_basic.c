/* blush-client subjects | set: one request each, no reconnect (a one-shot
 * command should fail fast when the server is not there). */
#include <stdlib.h>
#include <string.h>

#include "bcli.h"

typedef struct oneshot {
    int done, rc;
    int json;
    blush_client *c;
    uv_timer_t timeout;
    double timeout_s;
    blush_client_state st;
    char target[140];
    int private_rig, strict;
} oneshot;

static void finish(oneshot *o, int rc)
{
    if (o->done) return;
    o->done = 1;
    o->rc = rc;
    uv_timer_stop(&o->timeout);
    uv_close((uv_handle_t *)&o->timeout, NULL);
    blush_client_destroy(o->c);
}

static void on_timeout(uv_timer_t *t)
{
    oneshot *o = t->data;
    bcli_error("no answer from %s:%d within %g s", bcli_opts.host, bcli_opts.port, o->timeout_s);
    finish(o, BCLI_FAIL);
}

static void on_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    oneshot *o = user;
    if (ev == BLUSH_CLIENT_EV_STOPPED || ev == BLUSH_CLIENT_EV_DISCONNECTED) {
        if (!o->done) bcli_error("%s", e ? e->msg : "connection lost");
        finish(o, BCLI_FAIL);
    }
}

static int start(uv_loop_t *loop, oneshot *o)
{
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.reconnect = -1;
    cfg.sync_ms = -1;
    cfg.on_event = on_event;
    cfg.user = o;
    blush_client_error err;
    if (blush_client_create(loop, &cfg, &o->c, &err) < 0) {
        bcli_error("%s", err.msg);
        return BCLI_FAIL;
    }
    uv_timer_init(loop, &o->timeout);
    o->timeout.data = o;
    uv_timer_start(&o->timeout, on_timeout, (uint64_t)(o->timeout_s * 1000), 0);
    return 0;
}

static void json_str(const char *s)
{
    /* Names are [A-Za-z0-9_.-] and [a-z0-9_]: nothing to escape. */
    printf("\"%s\"", s);
}

static void on_list(blush_client *c, int status, const blush_client_error *e, const blush_client_subject *s, int n,
                    void *user)
{
    (void)c;
    oneshot *o = user;
    if (status < 0) {
        bcli_error("LIST: %s", e ? e->msg : blush_client_strerror(status));
        finish(o, BCLI_FAIL);
        return;
    }
    if (o->json) {
        printf("[");
        for (int i = 0; i < n; i++) {
            printf("%s{\"name\":", i ? "," : "");
            json_str(s[i].name);
            printf(",\"width\":%d,\"height\":%d,\"bases\":[", s[i].width, s[i].height);
            for (int j = 0; j < s[i].nbases; j++) {
                if (j) printf(",");
                json_str(s[i].bases[j]);
            }
            printf("]}");
        }
        printf("]\n");
    } else {
        for (int i = 0; i < n; i++) {
            printf("%s %dx%d", s[i].name, s[i].width, s[i].height);
            for (int j = 0; j < s[i].nbases; j++) printf("%s%s", j ? "," : " ", s[i].bases[j]);
            printf("\n");
        }
    }
    finish(o, BCLI_OK);
}

int bcli_subjects_main(int argc, char **argv)
{
    oneshot o = { .timeout_s = 10 };
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] subjects [--json] [--timeout S]\n\n"
               "Lists the server's subjects: name, size and basis names (one a line, or a\n"
               "JSON array with --json).\n");
        return BCLI_OK;
    }
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) o.json = 1;
        else if (!strcmp(argv[i], "--timeout") && i + 1 < argc) {
            if (bcli_parse_double(argv[++i], 0.1, 3600, &o.timeout_s) < 0)
                return bcli_usage_error("subjects", "--timeout \"%s\" is not 0.1..3600 seconds", argv[i]);
        } else return bcli_usage_error("subjects", "unexpected argument \"%s\"", argv[i]);
    }
    uv_loop_t loop;
    uv_loop_init(&loop);
    int rc = start(&loop, &o);
    if (rc == 0) {
        blush_client_list(o.c, on_list, &o);
        bcli_drain(&loop);
        rc = o.rc;
    }
    uv_loop_close(&loop);
    return rc;
}

static void on_ack(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    oneshot *o = user;
    if (status < 0) {
        bcli_error("set %s: %s", o->target, e ? e->msg : blush_client_strerror(status));
        finish(o, BCLI_FAIL);
        return;
    }
    /* What the rig now evaluates: MODEL.md section 3 divides the weights
     * by their sum above 1, which the user should see, not discover. */
    double sum = 0;
    for (int i = 0; i < o->st.n; i++) sum += o->st.weights[i];
    double k = sum > 1.0 ? 1.0 / sum : 1.0;
    printf("set %s:", o->target);
    int any = 0;
    for (int i = 0; i < o->st.n; i++)
        if (o->st.weights[i] > 0) {
            printf(" %s=%.4g", o->st.names[i], o->st.weights[i] * k);
            any = 1;
        }
    if (!any) printf(" neutral");
    printf(", global scale %.4g", o->st.global_scale);
    if (sum > 1.0) printf(" (the weights sum to %.4g > 1, so each was divided by the sum: MODEL.md section 3)", sum);
    printf("\n");
    finish(o, BCLI_OK);
}

static void on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                    const blush_client_rig_info *info, void *user)
{
    oneshot *o = user;
    if (status < 0) {
        bcli_error("open %s: %s", o->target, e ? e->msg : blush_client_strerror(status));
        finish(o, BCLI_FAIL);
        return;
    }
    /* Name the missing basis here, with what the subject has, rather than
     * leave the user with a bare NOT_FOUND. */
    for (int i = 0; i < o->st.n; i++) {
        int found = 0;
        for (int j = 0; j < info->nbases; j++) found |= !strcmp(info->bases[j], o->st.names[i]);
        if (!found) {
            char list[2048] = "";
            size_t off = 0;
            for (int j = 0; j < info->nbases && off < sizeof list - 40; j++)
                off += (size_t)snprintf(list + off, sizeof list - off, "%s%s", j ? ", " : "", info->bases[j]);
            bcli_error("set %s: subject has no basis \"%s\" (it has: %s)", o->target, o->st.names[i], list);
            finish(o, BCLI_FAIL);
            return;
        }
    }
    /* A shared rig that only this command holds ends when it exits, and
     * the state with it (PROTOCOL.md: an instance lives while held). Say
     * so; --strict makes it an error before anything is set. Servers
     * without the OPENED extension give no count (0): nothing to say. */
    /* A viewer's SET_STATE is refused (FORBIDDEN): that error alone says
     * it all, without a warning about holders first. */
    const blush_client_welcome *wel = blush_client_welcome_info(c);
    int viewer = wel && wel->role == 1;
    if (!viewer && !o->private_rig && info->holders == 1) {
        fprintf(stderr,
                "blush-client set: %s: %s: nobody else holds %s open, so this state ends when this command exits "
                "(open it first in a watch or a viewer%s)\n",
                o->strict ? "error" : "warning", o->target, o->target,
                o->strict ? "" : "; --strict makes this an error");
        if (o->strict) {
            finish(o, BCLI_FAIL);
            return;
        }
    }
    if (!viewer && o->private_rig && o->strict) {
        bcli_error("set %s: a private rig's state ends with this command (--strict)", o->target);
        finish(o, BCLI_FAIL);
        return;
    }
    if (blush_client_set_state(c, rig, &o->st, on_ack, o) < 0) {
        bcli_error("set %s: SET_STATE could not be sent", o->target);
        finish(o, BCLI_FAIL);
    }
}

int bcli_set_main(int argc, char **argv)
{
    oneshot o = { .timeout_s = 10 };
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] set SUBJECT[/INSTANCE] NAME=W ... [--global-scale G]\n"
               "                    [--strict] [--timeout S]\n\n"
               "Opens the rig, sends one SET_STATE (bases not named get weight 0) with ACK,\n"
               "waits for the server's OK and prints the state as applied (weights summing\n"
               "to more than 1 are each divided by the sum, MODEL.md section 3). A shared rig\n"
               "(SUBJECT/INSTANCE) keeps the state after this command exits only while\n"
               "another connection (a watch, a viewer) holds that instance open: the last\n"
               "holder's exit ends it. When nobody else holds it, set warns on stderr and\n"
               "still sets it (exit 0); with --strict it sets nothing and exits 1, as it\n"
               "does for a private rig.\n");
        return BCLI_OK;
    }
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    const char *target = NULL;
    blush_client_state_init(&o.st);
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--global-scale") && i + 1 < argc) {
            double g;
            if (bcli_parse_double(argv[++i], 0, 4, &g) < 0)
                return bcli_usage_error("set", "--global-scale \"%s\" is not a number in [0, 4]", argv[i]);
            o.st.global_scale = (float)g;
        } else if (!strcmp(argv[i], "--timeout") && i + 1 < argc) {
            if (bcli_parse_double(argv[++i], 0.1, 3600, &o.timeout_s) < 0)
                return bcli_usage_error("set", "--timeout \"%s\" is not 0.1..3600 seconds", argv[i]);
        } else if (!strcmp(argv[i], "--strict")) {
            o.strict = 1;
        } else if (argv[i][0] == '-') {
            return bcli_usage_error("set", "unknown option \"%s\"", argv[i]);
        } else if (!target) {
            target = argv[i];
        } else {
            blush_client_error err;
            if (blush_client_state_parse(&o.st, argv[i], &err) < 0) return bcli_usage_error("set", "%s", err.msg);
        }
    }
    if (!target) return bcli_usage_error("set", "missing SUBJECT[/INSTANCE]");
    if (bcli_parse_target(target, subject, instance) < 0)
        return bcli_usage_error("set", "\"%s\" is not SUBJECT[/INSTANCE] ([A-Za-z0-9_.-]{1,63} each)", target);
    snprintf(o.target, sizeof o.target, "%s", target);
    o.private_rig = !instance[0];
    if (!instance[0] && !o.strict)
        fprintf(stderr, "blush-client set: note: %s is a private rig; its state ends with this command "
                        "(name an instance, SUBJECT/INSTANCE, to share it)\n", subject);
    uv_loop_t loop;
    uv_loop_init(&loop);
    int rc = start(&loop, &o);
    if (rc == 0) {
        uint32_t rig = 0;
        blush_client_open(o.c, subject, instance, on_open, &o, &rig);
        /* The state goes out from on_open, after the OPENED: there a
         * missing basis is named and a lonely shared rig reported first. */
        bcli_drain(&loop);
        rc = o.rc;
    }
    uv_loop_close(&loop);
    return rc;
}
