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

static void reset(npc_instance *c) {
    ModelState *s = STATE(c);
    s->t = 0.0;
    s->x[0] = R(c, x_0), s->x[1] = R(c, y_0), s->x[2] = R(c, theta_0);
    s->h_hint = 0.0;
    s->n_steps = 0;
}

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    if (npc_require_nonnegative(c, "d", R(c, d))) return 1;
    if (npc_require_positive(c, "rtol", R(c, rtol)) || npc_require_positive(c, "atol", R(c, atol)))
        return 1;
    if (!s->have_plant) reset(c);
    s->have_plant = 1;
    return 0;
}

static void write(npc_instance *c) {
    const ModelState *s = STATE(c);
    R(c, x) = s->x[0], R(c, y) = s->x[1], R(c, theta) = s->x[2];
}

void model_initial_outputs(npc_instance *c) {
    reset(c);
    write(c);
}

int model_refresh_outputs(npc_instance *c) {
    (void)c;
    return 0;
}

int model_advance(npc_instance *c, double t, double dt) {
    ModelState *s = STATE(c);
    double u[2], x[3], h_next;
    long n;
    (void)t;
    u[0] = R(c, v), u[1] = R(c, w);
    if (npc_dopri5_interval(c, rhs, u, 3, s->t, s->x, s->t + dt, R(c, rtol), R(c, atol),
                            s->h_hint, x, &h_next, &n))
        return 1;
    s->x[0] = x[0], s->x[1] = x[1], s->x[2] = x[2];
    s->h_hint = h_next;
    s->t += dt;
    s->n_steps += n;
    write(c);
    return 0;
}
