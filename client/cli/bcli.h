/* blush-client: the thin client's commands and the helpers they share. */
#ifndef BLUSH_BCLI_H
#define BLUSH_BCLI_H

#include <stdio.h>
#include <uv.h>

#include "blush_client.h"

/* Exit codes of INTERFACES.md. */
enum { BCLI_OK = 0, BCLI_FAIL = 1, BCLI_USAGE = 2 };

/* Global options (before the command). */
typedef struct bcli_global {
    char host[256];
    int port;
    const char *token;
} bcli_global;

extern bcli_global bcli_opts;

int bcli_subjects_main(int argc, char **argv);
int bcli_set_main(int argc, char **argv);
int bcli_watch_main(int argc, char **argv);
int bcli_record_main(int argc, char **argv);
int bcli_play_main(int argc, char **argv);
int bcli_loadtest_main(int argc, char **argv);
int bcli_upload_main(int argc, char **argv);
int bcli_livelink_main(int argc, char **argv);

/* "blush-client: <message>" on stderr. */
void bcli_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
/* "blush-client CMD: <message>" on stderr; returns BCLI_USAGE. */
int bcli_usage_error(const char *cmd, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
int bcli_wants_help(int argc, char **argv);

/* Strict number parsing: the whole string, finite, in range; 0 or -1. */
int bcli_parse_int(const char *s, long lo, long hi, long *out);
int bcli_parse_double(const char *s, double lo, double hi, double *out);
/* "WxH", each 1..65535. */
int bcli_parse_size(const char *s, int *w, int *h);
/* "SUBJECT[/INSTANCE]" into buffers of BLUSH_CLIENT_SUBJECT_MAX. */
int bcli_parse_target(const char *s, char *subject, char *instance);

/* A config from the global options; the caller adds callbacks. */
void bcli_config(blush_client_config *cfg);

/* SIGINT/SIGTERM on the loop: calls fn(user) once per signal. */
typedef struct bcli_signals {
    uv_signal_t sigint, sigterm;
    void (*fn)(void *user);
    void *user;
    int count;
} bcli_signals;
void bcli_signals_start(uv_loop_t *loop, bcli_signals *s, void (*fn)(void *), void *user);
void bcli_signals_stop(bcli_signals *s);

/* Runs the loop until every handle is closed (after destroys). */
void bcli_drain(uv_loop_t *loop);

double bcli_now_s(void);

#endif
