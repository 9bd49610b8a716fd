/* Unicycle: the kinematic unicycle with an off-axis point d, eq. (28),
 *     Z_dot = G(theta) U = [v cos - d w sin, v sin + d w cos, w],
 * integrated over each communication step by adaptive Dormand-Prince 5(4) with U held:
 * taylor_npc.control.unicycle_model, taylor_npc.control.plant and plants/Unicycle.py. */
#include <math.h>

#include "npc_fmu.h"

static int rhs(npc_instance *c, const void *context, const double *x, double *dx) {
    const double *u = (const double *)context;
    double co = cos(x[2]), si = sin(x[2]), v = u[0], w = u[1], d = R(c, d);
    dx[0] = v * co - d * w * si; /* Eq. (28) */
    dx[1] = v * si + d * w * co;
    dx[2] = w;
    return 0;
}

#define PLANT_STATES 3

static void plant_start(npc_instance *c, double x0[PLANT_STATES]) {
    x0[0] = R(c, x_0), x0[1] = R(c, y_0), x0[2] = R(c, theta_0);
}

static void plant_inputs(npc_instance *c, double u[2]) { u[0] = R(c, v), u[1] = R(c, w); }

static void plant_write(npc_instance *c) {
    const ModelState *s = STATE(c);
    R(c, x) = s->x[0], R(c, y) = s->x[1], R(c, theta) = s->x[2];
}

#include "plant_integrated.h" /* reset, initial outputs, the integration over a step */

int model_configure(npc_instance *c) {
    return plant_configured(c); /* d, rtol, atol: their declared ranges are the whole rule */
}
