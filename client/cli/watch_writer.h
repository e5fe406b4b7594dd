/* blush-client watch --out: the disk writer. Frames are copied into a
 * bounded queue on the network loop and written by one worker thread, so
 * a slow disk never delays the loop (STYLE.md: the loop never blocks).
 * When the queue is full the newest frame is not saved and counted (a
 * live preview wants the stream on time more than every file), unless the
 * caller forces it in (--keep-all: the caller then stops reading the
 * socket until the queue drains, so the server's latest-wins skips states
 * instead, and every frame that arrives is saved).
 *
 * The folder may be shared by several watch processes at once: each
 * frame gets a number unique in the folder, claimed under an flock of
 * DIR/.blush-watch (which holds the next number), and index rows are
 * appended under the same lock, so rows of two processes never mix.
 *
 * Thread rules: ww_push, ww_state, ww_stats_get and ww_stop are called
 * from the loop thread only; the worker owns the files and the index. */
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
/* Applied states kept by (connection, seq) to label frames: a frame's
 * state is looked up when the frame is queued, a few states after its
 * STATE came; 256 is over 4 s of 60 Hz states. */
#define WW_STATES 256

enum { WW_SAVE_EXR = 1, WW_SAVE_PNG = 2 }; /* bits */
/* What to do with a folder that already has files. */
enum { WW_FOLDER_EMPTY_ONLY = 0, WW_FOLDER_APPEND = 1, WW_FOLDER_OVERWRITE = 2 };

/* The index's header (docs/FILES.md "watch --out folders"). */
#define WW_INDEX_HEADER "frame,watcher,seq,content,state,t_state_ns,t_ready_ns,t_recv_ns,timecode_ns,files"

typedef struct ww_job ww_job;

typedef struct ww_stats {
    uint64_t queued, written;
    uint64_t dropped; /* frames not saved: the queue was full (or no memory) */
    uint64_t files;
    uint64_t unknown_state; /* rows whose state is "unknown: ..." */
    int queue_max;          /* most frames waiting at once */
    int failed;             /* 1 after a write error (the message in ww_error) */
    long long first_number, last_number; /* the frame numbers this run used; 0 when none */
} ww_stats;

typedef struct ww_state_slot {
    uint32_t conn, seq;
    int used;
    int has_timecode;
    uint64_t timecode_ns;
    char text[1024];
} ww_state_slot;

typedef struct watch_writer {
    pthread_t thread;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    ww_job *head, *tail;
    int nq, stop, started;
    size_t qbytes, max_bytes;
    int max_frames;
    char dir[3800]; /* leaves room for the file names */
    int index_fd, lock_fd;
    long pid;
    ww_stats st;
    char error[1200];
    /* Worker only: the numbers of the latest states, so that the contents
     * of one state share a number (hemoglobin_000012 and albedo_000012). */
    struct { uint32_t conn, seq; long long number; unsigned contents; } nums[64];
    int nums_next;
    /* $BLUSH_WATCH_DISK_DELAY_MS: a pause before each frame's write, to
     * stand for a slow disk in tests (test_watch_out.sh). 0 normally.
     * $BLUSH_WATCH_QUEUE_FRAMES shortens the queue for the same tests. */
    long delay_ms;
    /* Applied states (under mu): a frame may come before its STATE, so
     * the worker looks again when it writes the row. */
    ww_state_slot states[WW_STATES];
    /* The newest STATE seen, and its condition: a row whose STATE has not
     * come yet waits for it briefly. */
    uint32_t newest_conn, newest_state;
    int any_state;
    char no_states[200]; /* why no state will come ("" while they may) */
    int state_fps;       /* the state stream's rate in force, for the reason of a skipped one */
    pthread_cond_t scv;
} watch_writer;

/* Prepares DIR (created by the caller) and starts the worker. A folder
 * with files is refused unless `mode` is APPEND (numbering goes on after
 * the highest number there) or OVERWRITE (watch's own frames and index
 * are removed first; other files stay). Returns 0; -2 when the folder is
 * refused (a usage error); -1 on other errors; the message in err. */
int ww_start(watch_writer *w, const char *dir, int mode, int max_frames, size_t max_bytes, char *err, size_t errlen);
/* Copies the frame and queues it. conn: the connection it came on (1,
 * 2, ... after reconnects), which with its seq names its state. save:
 * WW_SAVE_* bits for raw float frames (encoded frames are saved as they
 * came). lo/hi: the hemoglobin preview range. force: queue even over the
 * bounds (--keep-all). Returns 0 queued, 1 not saved (queue full or out of
 * memory). */
int ww_push(watch_writer *w, const blush_client_frame *f, uint32_t conn, int save, double lo, double hi, int force);
/* 1 when the queue is at its bounds (the caller may pause reading),
 * 0 when it is at most half full. */
int ww_full(watch_writer *w);
int ww_half_empty(watch_writer *w);
/* Records the applied state of (conn, seq) as text, for the index, with
 * its Live Link timecode when it carried one (has_timecode). */
void ww_state(watch_writer *w, uint32_t conn, uint32_t seq, const char *text, int has_timecode, uint64_t timecode_ns);
/* No STATE will come (a 1.0 server, a refused subscription): rows say
 * "unknown: <why>". fps: the state stream's rate when it does come. */
void ww_states_unavailable(watch_writer *w, const char *why);
void ww_states_fps(watch_writer *w, int fps);
/* A copy of the counters and, when failed, the first error. */
void ww_stats_get(watch_writer *w, ww_stats *out, char *err, size_t errlen);
/* Frames still queued (for the message at exit). */
int ww_pending(watch_writer *w);
/* Writes what is queued, stops the worker, closes the index. */
void ww_stop(watch_writer *w);

#endif
