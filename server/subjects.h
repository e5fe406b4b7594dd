/* subjects.h — the subjects layer: the loop's registry of loaded subjects
 * (find, add, replace, release; the one place that frees a subject) and
 * the subject files on disk (the folder scan of start-up and reload, the
 * stale-temporary sweep), all in subjects.c.
 *
 * Threads: the registry and every srv_subject's count belong to the loop
 * thread; srv_load_subjects runs on job threads and at start-up, never on
 * the loop. */
#ifndef BLUSH_SRV_SUBJECTS_H
#define BLUSH_SRV_SUBJECTS_H

#include <stddef.h>

#include "jobs.h"
#include "rig.h"
#include "wire.h"

struct srv_subjects;

/* A subject as the loop holds it: the registry keeps one reference, every
 * rig and in-flight job on it one more, so a reload never pulls data from
 * under a stream. */
typedef struct srv_subject {
    int refs;
    rig_subject *s; /* immutable once here */
    struct srv_subjects *reg;
    /* The render thread has seen it: it must forget it (on that thread)
     * before the memory is freed, so a later subject at the same address
     * never hits a stale GPU copy. */
    int rendered;
} srv_subject;

/* A subject the renderer has seen, to be forgotten on the GL lane and
 * then freed there (srv_subject_release; the work is the registry's
 * forget_work). */
typedef struct srv_forget_job {
    srv_job job;
    rig_subject *subject; /* owned */
} srv_forget_job;

/* The registry, sorted by name as LIST shows it. */
typedef struct srv_subjects {
    srv_subject **items;
    int n;
    /* Where a rendered subject's forget job goes, and its work: the
     * renderer lives in the streams layer's job threads (frame_work.c),
     * which this layer must not name. */
    srv_jobs *jobs;
    void (*forget_work)(srv_job *job, srv_worker *w);
} srv_subjects;

/* An empty registry whose rendered subjects are forgotten by forget_work
 * on jobs' GL lane (when that lane runs; otherwise freed at once). */
void srv_subjects_init(srv_subjects *reg, srv_jobs *jobs, void (*forget_work)(srv_job *, srv_worker *));
/* The subject named name[0..len), or NULL; no reference taken. */
srv_subject *srv_subject_find(const srv_subjects *reg, const char *name, size_t len);
/* Drops one reference; the last one frees the subject (through the GL
 * lane when the renderer has seen it). */
void srv_subject_release(srv_subject *s);
/* Replaces the whole registry with loaded[0..n) (sorted; ownership of each
 * passes, the array stays the caller's). Out of memory: the old subjects
 * stay, the new ones are freed, logged. */
void srv_subjects_replace(srv_subjects *reg, rig_subject **loaded, int n);
/* Adds s (ownership passes), replacing one of the same name, keeping the
 * order. Out of memory: s is freed, the registry unchanged. */
void srv_subject_add(srv_subjects *reg, rig_subject *s);
/* A subject file the folder scan could not read (srv_load_subjects):
 * its subject name and why. */
typedef struct srv_skipped_file {
    char name[WIRE_NAME_MAX + 1];
    char why[512];
} srv_skipped_file;
typedef struct srv_skipped {
    srv_skipped_file *items; /* malloc'd; srv_skipped_free */
    int n, cap;
} srv_skipped;
void srv_skipped_free(srv_skipped *k);
/* A reload's swap: like srv_subjects_replace, except that a subject whose
 * file is in skipped (unreadable now: half copied, say) and that the
 * registry holds stays, the loaded version served on until a new file
 * reads cleanly. Returns how many were kept that way; each one's name is
 * set in kept[i] (the caller's array of skipped->n entries, may be NULL). */
int srv_subjects_reload(srv_subjects *reg, rig_subject **loaded, int n, const srv_skipped *skipped, int *kept);
/* Releases the registry's reference on every subject and frees the array
 * (subjects still held by rigs or jobs live on until released). */
void srv_subjects_free(srv_subjects *reg);

/* Reads every subject file of dir (names [A-Za-z0-9_.-]{1,63}.exr);
 * unreadable ones are logged, skipped, and listed in skipped (may be
 * NULL). For startup and the reload job (subjects.c). Also removes
 * interrupted-write temporaries (.NAME.exr.up.PID.ID[.tmp.PID.N]) older
 * than stale_s seconds (0: none), logging each. */
int srv_load_subjects(const char *dir, int stale_s, rig_subject ***out, int *n, srv_skipped *skipped, char *err,
                      size_t errlen);

#endif
