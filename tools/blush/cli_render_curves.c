/* blush render --curves: frames from face-tracking curves (a Live Link Face
 * take, docs/RENDER.md "Curves"). The curves set the blend shapes and turn
 * the head; the hemoglobin comes from the --set state as usual. Kept apart
 * from cli_render.c so the one option stays one hook there. */
#include "cli.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd.h"

/* OUT with the row number before the extension: take.png -> take_000012.png. */
static void numbered(const char *out, int row, char *dst, size_t cap)
{
    const char *dot = strrchr(out, '.');
    size_t base = dot ? (size_t)(dot - out) : strlen(out);
    snprintf(dst, cap, "%.*s_%06d%s", (int)base, out, row, dot ? dot : "");
}

int cli__render_curves(rnd_renderer *r, const rig_subject *s, const rig_state *st, const rnd_view *view0,
                       const char *take_path, int frame, const char *outp, char *msg, size_t msglen)
{
    face_arkit_take take;
    int n = face_arkit_take_load(take_path, 60.0, &take, msg, msglen);
    if (n < 0) return n;
    int rc = 0;
    if (frame >= take.n) {
        snprintf(msg, msglen, "--frame %d: %s has %d rows", frame, take_path, take.n);
        face_arkit_take_free(&take);
        return RIG_ERANGE;
    }
    rnd_view view = *view0;
    size_t npix = (size_t)view.width * view.height;
    uint8_t *rgb = malloc(npix * 3);
    if (!rgb) {
        snprintf(msg, msglen, "out of memory");
        face_arkit_take_free(&take);
        return RIG_ENOMEM;
    }
    /* One row: OUT itself; a whole take: one numbered file per row. */
    int first = frame >= 0 ? frame : 0, last = frame >= 0 ? frame : take.n - 1;
    for (int row = first; row <= last && rc == 0; row++) {
        view.arkit_curves = take.curves[row];
        rc = rnd_render(r, s, st, &view, rgb, msg, msglen);
        if (rc < 0) break;
        char path[4200];
        if (first == last) snprintf(path, sizeof path, "%s", outp);
        else numbered(outp, row, path, sizeof path);
        rig_error err;
        if (rig_png_write(path, view.width, view.height, 3, rgb, &err) < 0) {
            snprintf(msg, msglen, "%s", err.msg);
            rc = err.code ? err.code : RIG_EIO;
        }
    }
    if (rc == 0 && first != last) fprintf(stderr, "blush render: %d frames from %s\n", last - first + 1, take_path);
    free(rgb);
    face_arkit_take_free(&take);
    return rc;
}
