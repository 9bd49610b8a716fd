/* UnicycleReference: the reference unicycle (29) with constant v_ref, w_ref.
 *
 *     theta_ref = theta0 + w t,  x_ref = x0 + v/w (sin theta_ref - sin theta0),
 *     y_ref = y0 - v/w (cos theta_ref - cos theta0),
 *     Z_ref_dot = [v cos theta_ref, v sin theta_ref, w]                   (29)
 *
 * or, with offset_reading (erratum 7), the point at distance d ahead of the reference
 * unicycle: Z_ref + d [cos theta_ref - cos theta0, sin theta_ref - sin theta0, 0],
 * Z_ref_dot = G(theta_ref) U_ref with the d terms of (28).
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
    double th = th0 + w * t, x, y, co, si;
    if (w != 0.0) {
        x = R(c, x_ref0) + v / w * (sin(th) - sin(th0));
        y = R(c, y_ref0) - v / w * (cos(th) - cos(th0));
    } else {
        x = R(c, x_ref0) + v * t * cos(th);
        y = R(c, y_ref0) + v * t * sin(th);
    }
    co = cos(th), si = sin(th);
    R(c, theta_ref) = th, R(c, theta_dot_ref) = w;
    if (B(c, offset_reading)) {
        /* Z_ref_dot = G(theta_ref) U_ref with the d terms of (28) (erratum 7): the
         * integrals of -d w sin(th) and d w cos(th) are d (cos th - cos th0) and
         * d (sin th - sin th0) */
        double dd = R(c, d);
        R(c, x_ref) = x + dd * (co - cos(th0));
        R(c, y_ref) = y + dd * (si - sin(th0));
        R(c, x_dot_ref) = v * co - dd * w * si; /* Eq. (28) applied to (29) */
        R(c, y_dot_ref) = v * si + dd * w * co;
        return;
    }
    R(c, x_ref) = x, R(c, y_ref) = y;
    R(c, x_dot_ref) = v * co, R(c, y_dot_ref) = v * si; /* Eq. (29) */
}

#include "reference_evaluated.h" /* initial outputs, the outputs after each step */
