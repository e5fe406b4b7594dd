/* The camera of a rendered view has one set of ranges, checked at every door
 * (blushd's SUBSCRIBE, `blush render`, `blush-client watch`, the renderer
 * itself), so a view one door takes is never refused by the next. */
#include "rig.h"

#include <math.h>
#include <stdio.h>

int rig_camera_check(double yaw_deg, double pitch_deg, double distance_m, char *msg, size_t msglen)
{
    if (isfinite(yaw_deg) && isfinite(pitch_deg) && isfinite(distance_m) && fabs(yaw_deg) <= RIG_CAMERA_YAW_MAX_DEG &&
        fabs(pitch_deg) <= RIG_CAMERA_PITCH_MAX_DEG && distance_m >= 0.0 && distance_m <= RIG_CAMERA_DISTANCE_MAX_M)
        return 0;
    if (msg && msglen)
        snprintf(msg, msglen,
                 "camera yaw %g, pitch %g, distance %g: yaw within ±%g degrees, pitch within ±%g, distance 0..%g m "
                 "(0 fits the heads)",
                 yaw_deg, pitch_deg, distance_m, RIG_CAMERA_YAW_MAX_DEG, RIG_CAMERA_PITCH_MAX_DEG,
                 RIG_CAMERA_DISTANCE_MAX_M);
    return RIG_ERANGE;
}
