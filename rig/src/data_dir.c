/* Where the installed data files are (spectra, face mesh, web viewer):
 * one lookup for every program, so an installed or moved tree finds its
 * own files and a build-tree run finds the source tree's. docs/FILES.md
 * ("Data files") documents the order. */
#include "rig.h"

#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#ifndef BLUSH_SOURCE_DIR
#define BLUSH_SOURCE_DIR "."
#endif

static char exe_data[PATH_MAX];
static pthread_once_t exe_once = PTHREAD_ONCE_INIT;

static int is_dir(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

/* <folder of the running program>/../share/blush, when it holds the
 * spectra: that is what `cmake --install` lays out. Computed once; the
 * program does not move while it runs. */
static void find_exe_data(void)
{
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    if (n <= 0) return;
    exe[n] = 0;
    char *slash = strrchr(exe, '/');
    if (!slash) return;
    *slash = 0;
    char cand[PATH_MAX + 32], spectra[PATH_MAX + 48];
    if (snprintf(cand, sizeof cand, "%s/../share/blush", exe) >= (int)sizeof cand) return;
    if (snprintf(spectra, sizeof spectra, "%s/spectra", cand) >= (int)sizeof spectra) return;
    if (!is_dir(spectra)) return;
    char real[PATH_MAX];
    const char *best = realpath(cand, real) ? real : cand;
    if (strlen(best) < sizeof exe_data) memcpy(exe_data, best, strlen(best) + 1);
}

const char *rig_data_dir(void)
{
    const char *e = getenv("BLUSH_DATA_DIR");
    if (e && *e) return e;
    pthread_once(&exe_once, find_exe_data);
    if (exe_data[0]) return exe_data;
    return BLUSH_SOURCE_DIR "/data";
}
