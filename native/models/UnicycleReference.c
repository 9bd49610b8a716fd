/* UnicycleReference: the reference unicycle (29) with constant v_ref, w_ref.
 *
 *     theta_ref = theta0 + w t,  x_ref = x0 + v/w (sin theta_ref - sin theta0),
 *     y_ref = y0 - v/w (cos theta_ref - cos theta0),
 *     Z_ref_dot = [v cos theta_ref, v sin theta_ref, w]                   (29)
 *
 * taylor_npc.control.references.UnicycleReference and fmu_src/UnicycleReference.py. */
#include <math.h>

#include "npc_fmu.h"

int model_configure(npc_instance *c) {
    (void)c; /* the glue checks every parameter against its declaration: nothing else */
    return 0;
}

static void evaluate(npc_instance *c, double t) {
    double v = R(c, v_ref), w = R(c, w_ref), th0 = R(c, theta_ref0);
    double th = th0 + w * t, x, y;
    if (w != 0.0) {
        x = R(c, x_ref0) + v / w * (sin(th) - sin(th0));
        y = R(c, y_ref0) - v / w * (cos(th) - cos(th0));
    } else {
        x = R(c, x_ref0) + v * t * cos(th);
        y = R(c, y_ref0) + v * t * sin(th);
    }
    R(c, x_ref) = x, R(c, y_ref) = y, R(c, theta_ref) = th;
    R(c, x_dot_ref) = v * cos(th), R(c, y_dot_ref) = v * sin(th), R(c, theta_dot_ref) = w;
}

#include "reference_evaluated.h" /* initial outputs, the outputs after each step */
