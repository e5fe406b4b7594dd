/* blush-client watch --out: the disk writer. Frames are copied into a
 * bounded queue on the network loop and written by one worker thread, so
 * a slow disk never delays the loop (STYLE.md: the loop never blocks).
 * When the queue is full the newest frame is dropped and counted: a live
 * preview wants the stream on time more than every file.
 *
 * Thread rules: ww_push, ww_stats and ww_stop are called from the loop
 * thread only; the worker owns the files and the index. */
#ifndef BLUSH_WATCH_WRITER_H
#define BLUSH_WATCH_WRITER_H

#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "blush_client.h"

/* Frames waiting for the disk: at most 64 (about 2 s of a 30 fps stream)
 * and 64 MiB of copies (16 frames of 1024² f32 hemoglobin, 5 of 1024² RGB
 * f32). The bytes bound also bounds the wait at exit, when what is queued
 * is still written: measured ~0.7 s per 1024² EXR + colour PNG on a
 * loaded 2-core machine, so about 11 s at worst there. */
#define WW_QUEUE_FRAMES 64
#define WW_QUEUE_BYTES (64u << 20)

enum { WW_SAVE_EXR = 1, WW_SAVE_PNG = 2 }; /* bits */

typedef struct ww_job ww_job;

typedef struct ww_stats {
    uint64_t queued, written, dropped; /* frames */
    uint64_t files;
    int queue_max;                     /* most frames waiting at once */
    int failed;                        /* 1 after a write error (the message in ww_error) */
} ww_stats;

typedef struct watch_writer {
    pthread_t thread;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    ww_job *head, *tail;
    int nq, stop, started;
    size_t qbytes, max_bytes;
    int max_frames;
    char dir[3800]; /* leaves room for the file names */
    FILE *index;
    ww_stats st;
    char error[1200];
    /* Worker only: the highest seq saved per content, to tell a repeated
     * seq (a reconnect, a server restart) from a new one. */
    long long last_seq[8];
    /* $BLUSH_WATCH_DISK_DELAY_MS: a pause before each frame's write, to
     * stand for a slow disk in tests (test_watch_out.sh). 0 normally. */
    long delay_ms;
    /* Applied states by seq (under mu): a frame may come before its STATE,
     * so the worker looks the state up when it writes the row. */
    struct { uint32_t seq; int used; char text[1024]; } states[64];
    /* The newest STATE seq seen, and its condition: a row whose STATE has
     * not come yet waits for it briefly (the state stream delivers the
     * latest state, so a frame newer than every STATE seen gets one). */
    uint32_t newest_state;
    int any_state;
    pthread_cond_t scv;
} watch_writer;

/* Starts the worker and opens DIR/index.csv (header written). Returns 0,
 * or -1 with a message in err. */
int ww_start(watch_writer *w, const char *dir, int max_frames, size_t max_bytes, char *err, size_t errlen);
/* Copies the frame and queues it; `state` (may be NULL) is the applied
 * state of that seq as text, for the index. save: WW_SAVE_* bits for raw
 * float frames (encoded frames are saved as they came). lo/hi: the
 * hemoglobin preview range. Returns 0 queued, 1 dropped (queue full or
 * out of memory). */
int ww_push(watch_writer *w, const blush_client_frame *f, int save, double lo, double hi, const char *state);
/* Records the applied state of a seq as text, for the index. */
void ww_state(watch_writer *w, uint32_t seq, const char *text);
/* The name a frame of this content and seq gets (without a repeat suffix). */
void ww_name(const watch_writer *w, int content, uint32_t seq, char *buf, size_t len);
/* A copy of the counters and, when failed, the first error. */
void ww_stats_get(watch_writer *w, ww_stats *out, char *err, size_t errlen);
/* Frames still queued (for the message at exit). */
int ww_pending(watch_writer *w);
/* Writes what is queued, stops the worker, closes the index. */
void ww_stop(watch_writer *w);

#endif
