/* The disk writer of blush-client watch --out (watch_writer.h). */
#include "watch_writer.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "rig.h"
#include "wire.h"

/* How long a row waits for a STATE that is on its way: one state stream
 * period at 4 fps, far above loopback delays. */
#define WW_STATE_WAIT_MS 250
/* The folder's lock and next frame number. */
#define WW_LOCK_NAME ".blush-watch"

struct ww_job {
    ww_job *next;
    int content, encoding, width, height, save;
    uint32_t seq, conn;
    uint64_t t_state, t_ready, t_recv;
    double lo, hi;
    char state[1024];
    int has_timecode; /* the state's Live Link timecode (protocol 1.2), when it had one */
    uint64_t timecode_ns;
    size_t size;
    uint8_t data[]; /* the frame's payload, copied */
};

/* ---- the folder: names, numbers, lock ---- */

/* The frame number of one of watch's own file names,
 * <content>_<digits>[-<digits>].<exr|png|jpg> (the older names with a
 * repeat suffix included), else -1. */
static long long own_number(const char *name)
{
    static const char *contents[] = { "hemoglobin_", "albedo_", "frame_" };
    const char *p = NULL;
    for (size_t i = 0; i < sizeof contents / sizeof contents[0] && !p; i++)
        if (!strncmp(name, contents[i], strlen(contents[i]))) p = name + strlen(contents[i]);
    if (!p || *p < '0' || *p > '9') return -1;
    long long v = 0;
    int nd = 0;
    for (; *p >= '0' && *p <= '9'; p++, nd++) {
        if (nd >= 15) return -1;
        v = v * 10 + (*p - '0');
    }
    if (*p == '-') {
        p++;
        if (*p < '0' || *p > '9') return -1;
        while (*p >= '0' && *p <= '9') p++;
    }
    if (strcmp(p, ".exr") && strcmp(p, ".png") && strcmp(p, ".jpg")) return -1;
    return v;
}

/* The highest frame number in the folder (0 when none); with `remove`,
 * deletes watch's own frames instead (--overwrite). */
static long long scan_folder(const char *dir, int remove_own, char *err, size_t errlen)
{
    DIR *d = opendir(dir);
    if (!d) {
        snprintf(err, errlen, "%.900s: %s", dir, strerror(errno));
        return -1;
    }
    long long hi = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        long long v = own_number(e->d_name);
        if (v < 0) continue;
        if (remove_own) {
            char path[4200];
            snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
            if (unlink(path) < 0 && errno != ENOENT) {
                snprintf(err, errlen, "--overwrite: cannot remove %.900s: %s", path, strerror(errno));
                closedir(d);
                return -1;
            }
        } else if (v > hi) {
            hi = v;
        }
    }
    closedir(d);
    return hi;
}

/* The first entry of a folder other than . and .., for the refusal. */
static int first_entry(const char *dir, char *name, size_t len, int *count)
{
    DIR *d = opendir(dir);
    if (!d) return -1;
    struct dirent *e;
    *count = 0;
    name[0] = 0;
    while ((e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        /* Name a file the user knows: a visible one over the lock file. */
        if (!(*count)++ || (name[0] == '.' && e->d_name[0] != '.')) snprintf(name, len, "%s", e->d_name);
    }
    closedir(d);
    return 0;
}

static long long read_next(int fd)
{
    char buf[64];
    ssize_t n = pread(fd, buf, sizeof buf - 1, 0);
    if (n <= 5 || strncmp(buf, "next ", 5)) return -1;
    buf[n] = 0;
    char *end;
    long long v = strtoll(buf + 5, &end, 10);
    if (end == buf + 5 || (*end && *end != '\n') || v < 1) return -1;
    return v;
}

static int write_next(int fd, long long v)
{
    char buf[64];
    int n = snprintf(buf, sizeof buf, "next %lld\n", v);
    if (pwrite(fd, buf, (size_t)n, 0) != n) return -1;
    return ftruncate(fd, n);
}

/* Under the folder's lock: the next number, and one past it stored. */
static long long claim_number(watch_writer *w, char *err, size_t errlen)
{
    if (flock(w->lock_fd, LOCK_EX) < 0) {
        snprintf(err, errlen, "%.900s/" WW_LOCK_NAME ": lock: %s", w->dir, strerror(errno));
        return -1;
    }
    long long v = read_next(w->lock_fd);
    if (v < 0) { /* unreadable (hand-edited?): start above what is there */
        v = scan_folder(w->dir, 0, err, errlen);
        if (v >= 0) v++;
    }
    if (v >= 0 && write_next(w->lock_fd, v + 1) < 0) {
        snprintf(err, errlen, "%.900s/" WW_LOCK_NAME ": %s", w->dir, strerror(errno));
        v = -1;
    }
    flock(w->lock_fd, LOCK_UN);
    return v;
}

/* One whole row at the end of the index, under the folder's lock, so the
 * rows of two watch processes never interleave. */
static int append_row(watch_writer *w, const char *row, size_t n, char *err, size_t errlen)
{
    if (flock(w->lock_fd, LOCK_EX) < 0) {
        snprintf(err, errlen, "%.900s/" WW_LOCK_NAME ": lock: %s", w->dir, strerror(errno));
        return -1;
    }
    int rc = 0;
    size_t off = 0;
    while (off < n) {
        ssize_t k = write(w->index_fd, row + off, n - off);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) {
            snprintf(err, errlen, "%.900s/index.csv: %s", w->dir, k < 0 ? strerror(errno) : "short write");
            rc = -1;
            break;
        }
        off += (size_t)k;
    }
    flock(w->lock_fd, LOCK_UN);
    return rc;
}

/* ---- saving one frame ---- */

/* Encoded bytes as they came, via a temporary name renamed into place so
 * a reader never sees half a file. */
static int write_bytes(const char *path, const uint8_t *data, size_t n, rig_error *err)
{
    char tmp[4400];
    snprintf(tmp, sizeof tmp, "%s.tmp.%d", path, (int)getpid());
    FILE *f = fopen(tmp, "wb");
    if (!f) return rig_error_set(err, RIG_EIO, "%s: %s", tmp, strerror(errno));
    size_t k = fwrite(data, 1, n, f);
    if (fclose(f) != 0 || k != n) {
        remove(tmp);
        return rig_error_set(err, RIG_EIO, "%s: write failed", tmp);
    }
    if (rename(tmp, path) != 0) {
        remove(tmp);
        return rig_error_set(err, RIG_EIO, "%s: %s", path, strerror(errno));
    }
    return 0;
}

/* Saves one frame as DIR/<content>_<number>.<ext>; the file names go into
 * `files` (';'-separated). OpenEXR files written here carry the frame's
 * seq, applied state and t_state as header attributes. */
static int save_job(watch_writer *w, const ww_job *j, long long number, char *files, size_t flen, rig_error *err)
{
    files[0] = 0;
    char base[4000];
    const char *cname = blush_client_content_name(j->content);
    snprintf(base, sizeof base, "%s/%s_%06lld", w->dir, cname ? cname : "content", number);
    char path[4100];
    int ch = wire_content_channels(j->content);
    int ss = wire_raw_sample_size(j->encoding);
    if (ss == 0) {
        const char *ext = j->encoding == BLUSH_CLIENT_ENC_PNG ? "png" : j->encoding == BLUSH_CLIENT_ENC_JPEG ? "jpg" : "exr";
        snprintf(path, sizeof path, "%s.%s", base, ext);
        snprintf(files, flen, "%s", path);
        return write_bytes(path, j->data, j->size, err);
    }
    if (ch == 0) return rig_error_set(err, RIG_EFORMAT, "frame of unknown content %d", j->content);
    size_t npix = (size_t)j->width * (size_t)j->height, nval = npix * (size_t)ch;
    if (npix == 0 || j->size != nval * (size_t)ss)
        return rig_error_set(err, RIG_EFORMAT, "frame has %zu bytes for %dx%d %s %s (expected %zu)", j->size, j->width,
                             j->height, cname ? cname : "?", blush_client_encoding_name(j->encoding), nval * (size_t)ss);
    if (j->encoding == BLUSH_CLIENT_ENC_U8) {
        snprintf(path, sizeof path, "%s.png", base);
        snprintf(files, flen, "%s", path);
        return rig_png_write(path, j->width, j->height, ch, j->data, err);
    }
    int rc = 0;
    float *v = malloc(nval * sizeof(float));
    float *pl = NULL;
    uint8_t *px = NULL;
    if (!v) return rig_error_set(err, RIG_ENOMEM, "out of memory");
    if (j->encoding == BLUSH_CLIENT_ENC_F32) wire_get_f32s(v, j->data, nval);
    else
        for (size_t i = 0; i < nval; i++) v[i] = wire_f16_to_f32((uint16_t)(j->data[2 * i] | (j->data[2 * i + 1] << 8)));
    if (j->save & WW_SAVE_EXR) {
        snprintf(path, sizeof path, "%s.exr", base);
        /* A u32 seq and a u64 time fit no OpenEXR number exactly: the seq
         * is an int while it fits, the time a decimal string. */
        char seq_s[16], t_s[24], tc_s[24];
        snprintf(seq_s, sizeof seq_s, "%u", j->seq);
        snprintf(t_s, sizeof t_s, "%llu", (unsigned long long)j->t_state);
        snprintf(tc_s, sizeof tc_s, "%llu", (unsigned long long)j->timecode_ns);
        rig_exr_attr at[5] = {
            j->seq <= 0x7fffffffu ? (rig_exr_attr){ "blush:seq", RIG_EXR_ATTR_INT, (int)j->seq, NULL }
                                  : (rig_exr_attr){ "blush:seq", RIG_EXR_ATTR_STRING, 0, seq_s },
            { "blush:state", RIG_EXR_ATTR_STRING, 0, j->state },
            { "blush:t_state", RIG_EXR_ATTR_STRING, 0, t_s },
            { "blush:frame", RIG_EXR_ATTR_INT, (int)(number & 0x7fffffff), NULL },
            { "blush:timecode", RIG_EXR_ATTR_STRING, 0, tc_s },
        };
        int nat = 3;
        if (number <= 0x7fffffff) at[nat++] = at[3];
        if (j->has_timecode) at[nat++] = at[4];
        if (ch == 1) {
            rig_exr_channel c1 = { "hemoglobin", v };
            rc = rig_exr_write_attrs(path, j->width, j->height, &c1, 1, j->encoding == BLUSH_CLIENT_ENC_F16, at, nat, err);
        } else {
            pl = malloc(nval * sizeof(float));
            if (!pl) { rc = rig_error_set(err, RIG_ENOMEM, "out of memory"); goto done; }
            for (size_t i = 0; i < npix; i++)
                for (int k = 0; k < 3; k++) pl[(size_t)k * npix + i] = v[i * 3 + (size_t)k];
            rig_exr_channel c3[3] = { { "B", pl + 2 * npix }, { "G", pl + npix }, { "R", pl } };
            rc = rig_exr_write_attrs(path, j->width, j->height, c3, 3, j->encoding == BLUSH_CLIENT_ENC_F16, at, nat, err);
        }
        if (rc < 0) goto done;
        snprintf(files, flen, "%s", path);
    }
    if (j->save & WW_SAVE_PNG) {
        snprintf(path, sizeof path, "%s.png", base);
        if (ch == 1) {
            /* The one hemoglobin colour mapping, with its colour bar. */
            rc = rig_hemoglobin_preview_png(path, v, j->width, j->height, j->lo, j->hi, err);
        } else {
            px = malloc(nval);
            if (!px) { rc = rig_error_set(err, RIG_ENOMEM, "out of memory"); goto done; }
            if (j->content == BLUSH_CLIENT_CONTENT_ALBEDO)
                for (size_t i = 0; i < nval; i++) px[i] = rig_linear_to_srgb8(v[i]);
            else
                for (size_t i = 0; i < nval; i++) {
                    float q = v[i] * 255.0f;
                    px[i] = (uint8_t)(q <= 0 ? 0 : q >= 255 ? 255 : q + 0.5f);
                }
            rc = rig_png_write(path, j->width, j->height, ch, px, err);
        }
        if (rc < 0) goto done;
        size_t used = strlen(files);
        snprintf(files + used, flen - used, "%s%s", used ? ";" : "", path);
    }
done:
    free(v);
    free(pl);
    free(px);
    return rc;
}

static size_t csv_field(char *out, size_t cap, const char *s)
{
    size_t n = 0;
    if (n < cap) out[n++] = '"';
    for (; *s && n + 2 < cap; s++) {
        if (*s == '"') out[n++] = '"';
        out[n++] = *s;
    }
    if (n < cap) out[n++] = '"';
    return n;
}

/* Under mu: the state of (conn, seq), or NULL. */
static const ww_state_slot *find_state(const watch_writer *w, uint32_t conn, uint32_t seq)
{
    const ww_state_slot *s = &w->states[seq % WW_STATES];
    return s->used && s->seq == seq && s->conn == conn ? s : NULL;
}

static void take_state(ww_job *j, const ww_state_slot *s)
{
    snprintf(j->state, sizeof j->state, "%s", s->text);
    j->has_timecode = s->has_timecode;
    j->timecode_ns = s->timecode_ns;
}

/* Worker, under mu: the state of a job whose STATE had not come when it
 * was queued: waits briefly for one on its way, else says why it is
 * unknown (a row is never left empty). */
static void resolve_state(watch_writer *w, ww_job *j)
{
    struct timespec until;
    clock_gettime(CLOCK_MONOTONIC, &until);
    until.tv_nsec += WW_STATE_WAIT_MS * 1000000L;
    if (until.tv_nsec >= 1000000000L) { until.tv_sec++; until.tv_nsec -= 1000000000L; }
    const ww_state_slot *s;
    while (!(s = find_state(w, j->conn, j->seq)) && !w->no_states[0] && !w->stop &&
           (!w->any_state || w->newest_conn != j->conn || (int32_t)(j->seq - w->newest_state) > 0) &&
           pthread_cond_timedwait(&w->scv, &w->mu, &until) == 0) {
    }
    if (s) {
        take_state(j, s);
        return;
    }
    if (w->no_states[0]) snprintf(j->state, sizeof j->state, "unknown: %s", w->no_states);
    else if (w->any_state && w->newest_conn == j->conn && (int32_t)(j->seq - w->newest_state) <= 0)
        snprintf(j->state, sizeof j->state,
                 "unknown: state %u never came on the state stream (at most %d states a second, latest wins)", j->seq,
                 w->state_fps);
    else
        snprintf(j->state, sizeof j->state, "unknown: no STATE for seq %u within %d ms", j->seq, WW_STATE_WAIT_MS);
    w->st.unknown_state++;
}

/* Worker: the number of this frame: the one its state already has in this
 * run (the other contents of the state), else a new one. */
static long long frame_number(watch_writer *w, const ww_job *j, char *err, size_t errlen)
{
    unsigned bit = 1u << (j->content & 15);
    for (int i = 0; i < 64; i++)
        if (w->nums[i].number > 0 && w->nums[i].conn == j->conn && w->nums[i].seq == j->seq &&
            !(w->nums[i].contents & bit)) {
            w->nums[i].contents |= bit;
            return w->nums[i].number;
        }
    long long n = claim_number(w, err, errlen);
    if (n < 0) return -1;
    w->nums[w->nums_next].conn = j->conn;
    w->nums[w->nums_next].seq = j->seq;
    w->nums[w->nums_next].number = n;
    w->nums[w->nums_next].contents = bit;
    w->nums_next = (w->nums_next + 1) % 64;
    return n;
}

static void *worker(void *arg)
{
    watch_writer *w = arg;
    pthread_mutex_lock(&w->mu);
    for (;;) {
        while (!w->head && !w->stop) pthread_cond_wait(&w->cv, &w->mu);
        ww_job *j = w->head;
        if (!j) break; /* stopping and drained */
        w->head = j->next;
        if (!w->head) w->tail = NULL;
        w->nq--;
        w->qbytes -= j->size;
        int failed = w->st.failed;
        if (!failed && !j->state[0]) resolve_state(w, j);
        pthread_mutex_unlock(&w->mu);
        static char files[9000], row[20000]; /* one worker thread */
        rig_error err = { 0 };
        if (w->delay_ms > 0) {
            struct timespec ts = { w->delay_ms / 1000, (w->delay_ms % 1000) * 1000000L };
            nanosleep(&ts, NULL);
        }
        int rc = 0;
        long long number = 0;
        if (!failed) {
            number = frame_number(w, j, err.msg, sizeof err.msg);
            rc = number < 0 ? -1 : save_job(w, j, number, files, sizeof files, &err);
        }
        if (!failed && rc == 0) {
            size_t n = (size_t)snprintf(row, sizeof row, "%lld,%ld/%u,%u,%s,", number, w->pid, j->conn, j->seq,
                                        blush_client_content_name(j->content));
            n += csv_field(row + n, sizeof row - n, j->state);
            n += (size_t)snprintf(row + n, sizeof row - n, ",%llu,%llu,%llu,", (unsigned long long)j->t_state,
                                  (unsigned long long)j->t_ready, (unsigned long long)j->t_recv);
            /* Empty for a state without a timecode (no Live Link); the
             * files stay the last column. */
            if (j->has_timecode) n += (size_t)snprintf(row + n, sizeof row - n, "%llu", (unsigned long long)j->timecode_ns);
            row[n++] = ',';
            n += csv_field(row + n, sizeof row - n - 1, files);
            row[n++] = '\n';
            rc = append_row(w, row, n, err.msg, sizeof err.msg); /* a reader of the index sees whole rows */
        }
        pthread_mutex_lock(&w->mu);
        if (!failed) {
            if (rc < 0) {
                w->st.failed = 1;
                snprintf(w->error, sizeof w->error, "%s", err.msg);
            } else {
                w->st.written++;
                for (const char *p = files; *p; p++) w->st.files += *p == ';';
                w->st.files += files[0] != 0;
                if (!w->st.first_number || number < w->st.first_number) w->st.first_number = number;
                if (number > w->st.last_number) w->st.last_number = number;
            }
        }
        free(j);
    }
    pthread_mutex_unlock(&w->mu);
    return NULL;
}

/* ---- start, push, stop ---- */

/* Under the folder's lock: --overwrite's removal, the next number, the
 * index's header (written to a new index, checked in an old one). */
static int prepare_locked(watch_writer *w, int mode, char *err, size_t errlen)
{
    char path[4200];
    snprintf(path, sizeof path, "%s/index.csv", w->dir);
    long long next = -1;
    if (mode == WW_FOLDER_OVERWRITE) {
        if (scan_folder(w->dir, 1, err, errlen) < 0) return -1;
        if (unlink(path) < 0 && errno != ENOENT) {
            snprintf(err, errlen, "--overwrite: cannot remove %.900s: %s", path, strerror(errno));
            return -1;
        }
        next = 1;
    } else {
        long long hi = scan_folder(w->dir, 0, err, errlen);
        if (hi < 0) return -1;
        next = read_next(w->lock_fd);
        if (next < hi + 1) next = hi + 1;
    }
    if (write_next(w->lock_fd, next) < 0) {
        snprintf(err, errlen, "%.900s/" WW_LOCK_NAME ": %s", w->dir, strerror(errno));
        return -1;
    }
    w->index_fd = open(path, O_RDWR | O_APPEND | O_CREAT | O_CLOEXEC, 0666);
    if (w->index_fd < 0) {
        snprintf(err, errlen, "%.900s: %s", path, strerror(errno));
        return -1;
    }
    struct stat sb;
    if (fstat(w->index_fd, &sb) < 0) {
        snprintf(err, errlen, "%.900s: %s", path, strerror(errno));
        return -1;
    }
    static const char header[] = WW_INDEX_HEADER "\n";
    if (sb.st_size == 0) {
        if (write(w->index_fd, header, sizeof header - 1) != (ssize_t)(sizeof header - 1)) {
            snprintf(err, errlen, "%.900s: %s", path, strerror(errno));
            return -1;
        }
        return 0;
    }
    char first[sizeof header];
    ssize_t n = pread(w->index_fd, first, sizeof first - 1, 0);
    first[n > 0 ? n : 0] = 0;
    if (n != (ssize_t)(sizeof header - 1) || strcmp(first, header)) {
        char *nl = strchr(first, '\n');
        if (nl) *nl = 0;
        snprintf(err, errlen,
                 "%s has the header \"%.80s\", not \"" WW_INDEX_HEADER "\": another program's or an older watch's "
                 "index; choose another --out folder or --overwrite",
                 path, first);
        return -2;
    }
    return 0;
}

int ww_start(watch_writer *w, const char *dir, int mode, int max_frames, size_t max_bytes, char *err, size_t errlen)
{
    memset(w, 0, sizeof *w);
    w->index_fd = w->lock_fd = -1;
    w->max_frames = max_frames;
    w->pid = (long)getpid();
    const char *d = getenv("BLUSH_WATCH_DISK_DELAY_MS");
    if (d && *d) {
        char *end;
        long v = strtol(d, &end, 10);
        if (*end || v < 0 || v > 60000) {
            snprintf(err, errlen, "BLUSH_WATCH_DISK_DELAY_MS=\"%s\" is not 0..60000", d);
            return -1;
        }
        w->delay_ms = v;
    }
    /* $BLUSH_WATCH_QUEUE_FRAMES: a shorter queue, so that tests fill it in
     * a second rather than in 64 frames. */
    const char *q = getenv("BLUSH_WATCH_QUEUE_FRAMES");
    if (q && *q) {
        char *end;
        long v = strtol(q, &end, 10);
        if (*end || v < 1 || v > max_frames) {
            snprintf(err, errlen, "BLUSH_WATCH_QUEUE_FRAMES=\"%s\" is not 1..%d", q, max_frames);
            return -1;
        }
        w->max_frames = (int)v;
    }
    w->max_bytes = max_bytes;
    if (strlen(dir) >= sizeof w->dir) {
        snprintf(err, errlen, "--out: a folder name of %zu bytes is too long (at most %zu)", strlen(dir),
                 sizeof w->dir - 1);
        return -1;
    }
    memcpy(w->dir, dir, strlen(dir) + 1);
    if (mode == WW_FOLDER_EMPTY_ONLY) {
        /* A second run into the same folder would mix two recordings under
         * one numbering: say so rather than guess which the user meant. */
        char name[256];
        int count = 0;
        if (first_entry(dir, name, sizeof name, &count) < 0) {
            snprintf(err, errlen, "%.900s: %s", dir, strerror(errno));
            return -1;
        }
        if (count > 0) {
            snprintf(err, errlen,
                     "--out %s is not empty (%d entr%s, such as \"%s\"): --append adds to it (numbering goes on), "
                     "--overwrite removes watch's frames and index there first",
                     dir, count, count == 1 ? "y" : "ies", name);
            return -2;
        }
    }
    char path[4200];
    snprintf(path, sizeof path, "%s/" WW_LOCK_NAME, dir);
    w->lock_fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0666);
    if (w->lock_fd < 0) {
        snprintf(err, errlen, "%.900s: %s", path, strerror(errno));
        return -1;
    }
    if (flock(w->lock_fd, LOCK_EX) < 0) {
        snprintf(err, errlen, "%.900s: lock: %s", path, strerror(errno));
        close(w->lock_fd);
        return -1;
    }
    int rc = prepare_locked(w, mode, err, errlen);
    flock(w->lock_fd, LOCK_UN);
    if (rc < 0) {
        if (w->index_fd >= 0) close(w->index_fd);
        close(w->lock_fd);
        w->index_fd = w->lock_fd = -1;
        return rc;
    }
    w->state_fps = 0;
    pthread_mutex_init(&w->mu, NULL);
    pthread_cond_init(&w->cv, NULL);
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&w->scv, &ca);
    pthread_condattr_destroy(&ca);
    rc = pthread_create(&w->thread, NULL, worker, w);
    if (rc != 0) {
        snprintf(err, errlen, "cannot start the writer thread: %s", strerror(rc));
        close(w->index_fd);
        close(w->lock_fd);
        w->index_fd = w->lock_fd = -1;
        pthread_cond_destroy(&w->cv);
        pthread_cond_destroy(&w->scv);
        pthread_mutex_destroy(&w->mu);
        return -1;
    }
    w->started = 1;
    return 0;
}

int ww_push(watch_writer *w, const blush_client_frame *f, uint32_t conn, int save, double lo, double hi, int force)
{
    pthread_mutex_lock(&w->mu);
    int full = w->nq >= w->max_frames || w->qbytes + f->size > w->max_bytes;
    if (full && !force) {
        w->st.dropped++;
        pthread_mutex_unlock(&w->mu);
        return 1;
    }
    pthread_mutex_unlock(&w->mu);
    /* The copy is made outside the lock: only this thread pushes. */
    ww_job *j = malloc(sizeof *j + f->size);
    if (!j) {
        pthread_mutex_lock(&w->mu);
        w->st.dropped++;
        pthread_mutex_unlock(&w->mu);
        return 1;
    }
    memset(j, 0, sizeof *j);
    j->content = f->content;
    j->encoding = f->encoding;
    j->width = f->width;
    j->height = f->height;
    j->save = save;
    j->seq = f->state_seq;
    j->conn = conn;
    j->t_state = f->t_state;
    j->t_ready = f->t_ready;
    j->t_recv = f->t_recv;
    j->lo = lo;
    j->hi = hi;
    j->size = f->size;
    memcpy(j->data, f->data, f->size);
    pthread_mutex_lock(&w->mu);
    const ww_state_slot *s = find_state(w, conn, f->state_seq);
    if (s) take_state(j, s);
    if (w->tail) w->tail->next = j;
    else w->head = j;
    w->tail = j;
    w->nq++;
    w->qbytes += j->size;
    w->st.queued++;
    if (w->nq > w->st.queue_max) w->st.queue_max = w->nq;
    pthread_cond_signal(&w->cv);
    pthread_mutex_unlock(&w->mu);
    return 0;
}

int ww_full(watch_writer *w)
{
    pthread_mutex_lock(&w->mu);
    int full = w->nq >= w->max_frames || w->qbytes >= w->max_bytes;
    pthread_mutex_unlock(&w->mu);
    return full;
}

int ww_half_empty(watch_writer *w)
{
    pthread_mutex_lock(&w->mu);
    int ok = w->nq <= w->max_frames / 2 && w->qbytes <= w->max_bytes / 2;
    pthread_mutex_unlock(&w->mu);
    return ok;
}

void ww_state(watch_writer *w, uint32_t conn, uint32_t seq, const char *text, int has_timecode, uint64_t timecode_ns)
{
    pthread_mutex_lock(&w->mu);
    ww_state_slot *s = &w->states[seq % WW_STATES];
    s->conn = conn;
    s->seq = seq;
    s->used = 1;
    snprintf(s->text, sizeof s->text, "%s", text);
    s->has_timecode = has_timecode;
    s->timecode_ns = timecode_ns;
    if (!w->any_state || w->newest_conn != conn || (int32_t)(seq - w->newest_state) > 0) {
        w->newest_state = seq;
        w->newest_conn = conn;
    }
    w->any_state = 1;
    pthread_cond_broadcast(&w->scv);
    pthread_mutex_unlock(&w->mu);
}

void ww_states_unavailable(watch_writer *w, const char *why)
{
    pthread_mutex_lock(&w->mu);
    snprintf(w->no_states, sizeof w->no_states, "%s", why);
    pthread_cond_broadcast(&w->scv);
    pthread_mutex_unlock(&w->mu);
}

void ww_states_fps(watch_writer *w, int fps)
{
    pthread_mutex_lock(&w->mu);
    w->state_fps = fps;
    pthread_mutex_unlock(&w->mu);
}

void ww_stats_get(watch_writer *w, ww_stats *out, char *err, size_t errlen)
{
    pthread_mutex_lock(&w->mu);
    *out = w->st;
    if (err && errlen) snprintf(err, errlen, "%.900s", w->error);
    pthread_mutex_unlock(&w->mu);
}

int ww_pending(watch_writer *w)
{
    pthread_mutex_lock(&w->mu);
    int n = w->nq;
    pthread_mutex_unlock(&w->mu);
    return n;
}

void ww_stop(watch_writer *w)
{
    if (!w->started) return;
    pthread_mutex_lock(&w->mu);
    w->stop = 1;
    pthread_cond_signal(&w->cv);
    pthread_cond_broadcast(&w->scv);
    pthread_mutex_unlock(&w->mu);
    pthread_join(w->thread, NULL);
    w->started = 0;
    if (w->index_fd >= 0) close(w->index_fd);
    if (w->lock_fd >= 0) close(w->lock_fd);
    w->index_fd = w->lock_fd = -1;
    pthread_cond_destroy(&w->cv);
    pthread_cond_destroy(&w->scv);
    pthread_mutex_destroy(&w->mu);
}
