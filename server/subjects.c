/* Subject files on disk: the folder scan of start-up and reload (job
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

int srv_load_subjects(const char *dir, int stale_s, rig_subject ***out, int *n, char *err, size_t errlen)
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
