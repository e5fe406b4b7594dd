/* The `blush` offline tool: one entry point per command, shared helpers. */
#ifndef BLUSH_CLI_H
#define BLUSH_CLI_H

#include <stdio.h>

#include "rig.h"

/* Exit codes of INTERFACES.md. */
enum { CLI_OK = 0, CLI_FAIL = 1, CLI_USAGE = 2 };

typedef int (*cli_main_fn)(int argc, char **argv);

typedef struct cli_command {
    const char *name;
    cli_main_fn main;
    const char *summary;
} cli_command;

/* Commands (argv[0] is the command name). */
int cli_synth_main(int argc, char **argv);
int cli_look_main(int argc, char **argv);
int cli_build_main(int argc, char **argv);
int cli_eval_main(int argc, char **argv);
int cli_transfer_main(int argc, char **argv);
int cli_info_main(int argc, char **argv);
int cli_bench_main(int argc, char **argv);
int cli_render_main(int argc, char **argv);
int cli_skin_main(int argc, char **argv);
int cli_lut_main(int argc, char **argv);
int cli_unmix_main(int argc, char **argv);
int cli_capture_main(int argc, char **argv);
int cli_infer_main(int argc, char **argv);

/* Benchmarks (argv[0] is the benchmark name). */
int cli_bench_eval_main(int argc, char **argv);
int cli_bench_stats_main(int argc, char **argv);
int cli_bench_stress_main(int argc, char **argv);
int cli_bench_render_main(int argc, char **argv);
int cli_bench_skin_main(int argc, char **argv);
int cli_bench_pareto_main(int argc, char **argv);
int cli_bench_capture_main(int argc, char **argv);
int cli_bench_unmix_main(int argc, char **argv);

/* Prints "blush: <message>" on stderr. */
void cli_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
/* Prints "blush <cmd>: <message>" and returns CLI_USAGE. */
int cli_usage_error(const char *cmd, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* True when path ends in ext (".exr"), in any case. */
int cli_has_ext(const char *path, const char *ext);
/* The one check of an output file's name, for every command that writes
 * files: a file named for one format must hold that format, so a name that
 * does not end in ext is refused before any work ("blush CMD: OPT "PATH"
 * must end in EXT (WHAT)", exit 2), never written as another format under
 * that name. NULL path passes. Returns 0 or CLI_USAGE. */
int cli_check_out_ext(const char *cmd, const char *opt, const char *path, const char *ext, const char *what);

/* A subject file read for a command. Its name becomes the one blushd and
 * blush-client use, the file name without ".exr" (what the server lists),
 * so that every message about it says that name; the name stored in the
 * file goes to stored (RIG_SUBJECT_NAME_MAX bytes), and is kept when the
 * file name is no valid subject name. */
int cli_subject_read(const char *path, rig_subject **out, char *stored, rig_error *err);
/* The name blushd would serve the file at path under (into buf,
 * RIG_SUBJECT_NAME_MAX bytes), or NULL when it would not serve it. */
const char *cli_served_name(const char *path, char *buf);
/* Prints `subject "SERVED"`, with ` (stored in the file as "STORED")`
 * where the two differ, on stdout: how every command names a subject file. */
void cli_print_subject_name(const char *path, const char *stored);

/* Strict number parsing: the whole string, finite, in range. */
int cli_parse_int(const char *s, long lo, long hi, long *out);
int cli_parse_float(const char *s, double lo, double hi, double *out);
/* "WxH" */
int cli_parse_size(const char *s, int *w, int *h);

/* True when argv[i] is "--help" or "-h". */
int cli_wants_help(int argc, char **argv);

/* A progress line on stderr for work that takes more than a second:
 * shown only when stderr is a terminal or BLUSH_PROGRESS=1 (=always: from
 * the first update and at every whole percent, not after a second and at
 * most four times a second, so logs and tests do not depend on the
 * machine's speed), never after cli_progress_quiet(). The percentage never
 * goes back. A job of several steps gives each its span of the whole
 * (cli_progress_span), and each step reports 0..1 of its own work. */
typedef struct cli_progress {
    const char *what;
    double t0, last;
    int shown;
    double f0, f1;  /* the current step's span of the whole (0, 1 at begin) */
    double done;    /* the furthest fraction of the whole reported */
    int pct;        /* the percentage last printed, -1 before the first */
} cli_progress;
void cli_progress_begin(cli_progress *p, const char *what);
/* Fraction of the current step (0..1). */
void cli_progress_update(cli_progress *p, double fraction);
/* The next step covers f0..f1 of the whole; reports its start. */
void cli_progress_span(cli_progress *p, double f0, double f1);
/* A callback for library code (rig_exr_write_progress, skin's progress):
 * ctx is the cli_progress. */
void cli_progress_cb(void *ctx, double fraction);
void cli_progress_end(cli_progress *p);
/* --quiet: no progress lines from here on, terminal or not. */
void cli_progress_quiet(void);

double cli_now(void);
/* Median of v[0..n) (sorts v). */
double cli_median(double *v, int n);

/* A worker pool for the command, one thread per CPU (BLUSH_THREADS overrides). */
rig_pool *cli_pool(void);

#endif
