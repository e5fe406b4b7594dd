/* The subjects layer: the loop's registry of loaded subjects, and the
 * subject files on disk: the folder scan of start-up and reload (job
 * threads and start-up only, never the loop) and the sweep of stale upload
 * temporaries. */
#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "net.h"
#include "subjects.h"
#include "wire.h"

/* ------------------------------------------------------------------ */
/* The registry (loop thread)                                          */

void srv_subjects_init(srv_subjects *reg, srv_jobs *jobs, void (*forget_work)(srv_job *, srv_worker *))
{
    memset(reg, 0, sizeof *reg);
    reg->jobs = jobs;
    reg->forget_work = forget_work;
}

srv_subject *srv_subject_find(const srv_subjects *reg, const char *name, size_t len)
{
    for (int i = 0; i < reg->n; i++) {
        const char *n = reg->items[i]->s->name;
        if (strlen(n) == len && memcmp(n, name, len) == 0) return reg->items[i];
    }
    return NULL;
}

static void forget_done(srv_job *job) { free(job); }

/* The GL lane could not take it: no renderer holds a copy then. */
static void forget_cancelled(srv_job *job, const char *why)
{
    (void)why;
    rig_subject_free(((srv_forget_job *)job)->subject);
    free(job);
}

void srv_subject_release(srv_subject *s)
{
    if (!s || --s->refs > 0) return;
    srv_subjects *reg = s->reg;
    if (s->rendered && reg && reg->forget_work && srv_jobs_lane_on(reg->jobs, SRV_LANE_GL)) {
        srv_forget_job *j = calloc(1, sizeof *j);
        if (j) {
            srv_job_init(&j->job, SRV_LANE_GL, reg->forget_work, forget_done, forget_cancelled, NULL);
            j->job.keep_on_stop = 1;
            j->subject = s->s;
            srv_jobs_submit(reg->jobs, &j->job);
            free(s);
            return;
        }
        /* Out of memory: leak the subject rather than risk a stale GPU copy. */
        free(s);
        return;
    }
    rig_subject_free(s->s);
    free(s);
}

static srv_subject *wrap(srv_subjects *reg, rig_subject *s)
{
    srv_subject *w = calloc(1, sizeof *w);
    if (!w) { rig_subject_free(s); return NULL; }
    w->refs = 1;
    w->s = s;
    w->reg = reg;
    return w;
}

void srv_subjects_replace(srv_subjects *reg, rig_subject **loaded, int n)
{
    srv_subject **arr = calloc((size_t)(n > 0 ? n : 1), sizeof *arr);
    if (!arr) {
        for (int i = 0; i < n; i++) rig_subject_free(loaded[i]);
        srv_log("reload: out of memory; keeping the old subjects");
        return;
    }
    int k = 0;
    for (int i = 0; i < n; i++)
        if ((arr[k] = wrap(reg, loaded[i]))) k++;
    for (int i = 0; i < reg->n; i++) srv_subject_release(reg->items[i]);
    free(reg->items);
    reg->items = arr;
    reg->n = k;
}

static int by_entry_name(const void *a, const void *b)
{
    const srv_subject *x = *(srv_subject *const *)a, *y = *(srv_subject *const *)b;
    return strcmp(x->s->name, y->s->name);
}

int srv_subjects_reload(srv_subjects *reg, rig_subject **loaded, int n, const srv_skipped *skipped, int *kept)
{
    int nk = skipped ? skipped->n : 0;
    srv_subject **arr = calloc((size_t)(n + nk > 0 ? n + nk : 1), sizeof *arr);
    if (!arr) {
        for (int i = 0; i < n; i++) rig_subject_free(loaded[i]);
        srv_log("reload: out of memory; keeping the old subjects");
        return 0;
    }
    int k = 0, nkept = 0;
    for (int i = 0; i < n; i++)
        if ((arr[k] = wrap(reg, loaded[i]))) k++;
    /* A file that exists but does not read is most often one being copied
     * in: dropping the subject would take it away from every viewer for a
     * file that is about to be good. The old version stays, with its own
     * reference, until a reload reads the file cleanly (or the file is
     * gone: then the subject goes). */
    for (int i = 0; i < nk; i++) {
        if (kept) kept[i] = 0;
        const char *name = skipped->items[i].name;
        srv_subject *old = srv_subject_find(reg, name, strlen(name));
        if (!old) continue;
        old->refs++;
        arr[k++] = old;
        if (kept) kept[i] = 1;
        nkept++;
    }
    qsort(arr, (size_t)k, sizeof *arr, by_entry_name);
    for (int i = 0; i < reg->n; i++) srv_subject_release(reg->items[i]);
    free(reg->items);
    reg->items = arr;
    reg->n = k;
    return nkept;
}

void srv_skipped_free(srv_skipped *k)
{
    free(k->items);
    memset(k, 0, sizeof *k);
}

void srv_subject_add(srv_subjects *reg, rig_subject *s)
{
    srv_subject *w = wrap(reg, s);
    if (!w) return;
    for (int i = 0; i < reg->n; i++) {
        if (strcmp(reg->items[i]->s->name, s->name) == 0) {
            srv_subject_release(reg->items[i]);
            reg->items[i] = w;
            return;
        }
    }
    srv_subject **na = realloc(reg->items, sizeof *na * (size_t)(reg->n + 1));
    if (!na) { srv_subject_release(w); return; }
    reg->items = na;
    /* Keep the registry sorted, as LIST shows it. */
    int i = reg->n;
    while (i > 0 && strcmp(na[i - 1]->s->name, s->name) > 0) { na[i] = na[i - 1]; i--; }
    na[i] = w;
    reg->n++;
}

void srv_subjects_free(srv_subjects *reg)
{
    for (int i = 0; i < reg->n; i++) srv_subject_release(reg->items[i]);
    free(reg->items);
    reg->items = NULL;
    reg->n = 0;
}

/* ------------------------------------------------------------------ */
/* Subject files on disk (job threads and start-up)                    */

static int by_name(const void *a, const void *b)
{
    const rig_subject *x = *(rig_subject *const *)a, *y = *(rig_subject *const *)b;
    return strcmp(x->name, y->name);
}

/* An interrupted upload leaves ".NAME.exr.up.PID.ID" or that plus
 * ".tmp.PID.N" (run_upload, rig/src/exr.c). Only names starting with '.'
 * are ever ours: a subject name never starts with one. */
static void remove_if_stale_temp(const char *dir, const char *name, int stale_s)
{
    if (stale_s <= 0 || name[0] != '.' || !strstr(name, ".exr.up.")) return;
    char path[4096 + 256];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    struct stat st;
    if (lstat(path, &st) != 0 || !S_ISREG(st.st_mode)) return;
    time_t now = time(NULL);
    if (now - st.st_mtime < stale_s) return;
    if (unlink(path) == 0) srv_log("removed stale upload temporary %s (%lld s old)", path, (long long)(now - st.st_mtime));
}

int srv_load_subjects(const char *dir, int stale_s, rig_subject ***out, int *n, srv_skipped *skipped, char *err,
                      size_t errlen)
{
    *out = NULL;
    *n = 0;
    DIR *d = opendir(dir);
    if (!d) {
        snprintf(err, errlen, "%s: cannot open subjects folder", dir);
        return SRV_EFAIL;
    }
    int cap = 0, cnt = 0;
    rig_subject **arr = NULL;
    if (SRV_ARRAY_RESERVE(arr, cnt, cap, 16) < 0) { closedir(d); snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    struct dirent *e;
    while ((e = readdir(d))) {
        size_t L = strlen(e->d_name);
        remove_if_stale_temp(dir, e->d_name, stale_s);
        if (L < 5 || strcmp(e->d_name + L - 4, ".exr") != 0) continue;
        wire_str base = { e->d_name, (uint16_t)(L - 4) };
        /* Temporary files of an interrupted write never match; nor do
         * hidden files ("..exr" from an older server is no subject). */
        if (L - 4 > WIRE_NAME_MAX || !wire_name_valid(base) || e->d_name[0] == '.') continue;
        char path[4096 + 256];
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        rig_subject *s = NULL;
        rig_error re;
        if (rig_subject_read(path, &s, &re) < 0) {
            srv_log("skipping subject %s: %s", path, re.msg);
            if (skipped && SRV_ARRAY_RESERVE(skipped->items, skipped->n, skipped->cap, 8) == 0) {
                srv_skipped_file *f = &skipped->items[skipped->n++];
                memcpy(f->name, e->d_name, L - 4);
                f->name[L - 4] = 0;
                snprintf(f->why, sizeof f->why, "%.500s", re.msg);
            }
            continue;
        }
        /* The protocol's subject name is the file name. */
        memcpy(s->name, e->d_name, L - 4);
        s->name[L - 4] = 0;
        if (SRV_ARRAY_RESERVE(arr, cnt, cap, 16) < 0) { rig_subject_free(s); break; }
        arr[cnt++] = s;
    }
    closedir(d);
    qsort(arr, (size_t)cnt, sizeof *arr, by_name);
    *out = arr;
    *n = cnt;
    return 0;
}
