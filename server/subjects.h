/* subjects.h — subject files on disk (subjects.c): the folder scan of
 * start-up and reload, and the stale-temporary sweep. Never on the loop. */
#ifndef BLUSH_SRV_SUBJECTS_H
#define BLUSH_SRV_SUBJECTS_H

#include <stddef.h>

#include "rig.h"

/* Reads every subject file of dir (names [A-Za-z0-9_.-]{1,63}.exr);
 * unreadable ones are logged and skipped. For startup and the reload job
 * (subjects.c). Also removes interrupted-write temporaries
 * (.NAME.exr.up.PID.ID[.tmp.PID.N]) older than stale_s seconds (0: none),
 * logging each. */
int srv_load_subjects(const char *dir, int stale_s, rig_subject ***out, int *n, char *err, size_t errlen);

#endif
