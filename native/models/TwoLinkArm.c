/* TwoLinkArm: the two-link rigid arm (31) with M, C, G of Section 3.2, payload mismatch
 * and viscous + smoothed Coulomb friction (errata 4 and 5), integrated over each
 * communication step by adaptive Dormand-Prince 5(4) with the torque held:
 * taylor_npc.control.arm_model, taylor_npc.control.plant and plants/TwoLinkArm.py. */
#include "npc_fmu.h"

static int rhs(npc_instance *c, const void *context, const double *x, double *dx) {
    const npc_arm_model *m = &STATE(c)->model;
    return npc_arm_rhs(c, m, x, (const double *)context, dx);
}

static void reset(npc_instance *c) {
    ModelState *s = STATE(c);
    s->t = 0.0;
    s->x[0] = R(c, q1_0), s->x[1] = R(c, q2_0), s->x[2] = R(c, q_dot1_0), s->x[3] = R(c, q_dot2_0);
    s->h_hint = 0.0;
    s->n_steps = 0;
}

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    npc_arm_parameters p;
    p.m1 = R(c, m1), p.m2 = R(c, m2), p.l1 = R(c, l1), p.l2 = R(c, l2);
    p.lc1 = R(c, lc1), p.lc2 = R(c, lc2), p.I1 = R(c, I1), p.I2 = R(c, I2), p.g = R(c, g);
    p.delta_m2 = R(c, delta_m2), p.delta_l2 = R(c, delta_l2), p.delta_I2 = R(c, delta_I2);
    p.f_v = R(c, f_v), p.f_c = R(c, f_c), p.coulomb_width = R(c, coulomb_width);
    if (npc_arm_check(c, &p)) return 1;
    if (npc_require_finite(c, "q1_0", R(c, q1_0)) || npc_require_finite(c, "q2_0", R(c, q2_0)) ||
        npc_require_finite(c, "q_dot1_0", R(c, q_dot1_0)) ||
        npc_require_finite(c, "q_dot2_0", R(c, q_dot2_0)))
        return 1;
    if (npc_require_positive(c, "rtol", R(c, rtol)) || npc_require_positive(c, "atol", R(c, atol)))
        return 1;
    npc_arm_model_init(&s->model, &p);
    if (!s->have_plant) reset(c); /* tuning mid-run keeps the state */
    s->have_plant = 1;
    return 0;
}

static void write(npc_instance *c) {
    const ModelState *s = STATE(c);
    R(c, q1) = s->x[0], R(c, q2) = s->x[1], R(c, q_dot1) = s->x[2], R(c, q_dot2) = s->x[3];
    R(c, n_steps) = (double)s->n_steps;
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
    double tau[2], x[4], h_next;
    long n;
    (void)t;
    tau[0] = R(c, tau1), tau[1] = R(c, tau2);
    /* PlantIntegrator.advance: the state is unchanged if the integration fails */
    if (npc_dopri5_interval(c, rhs, tau, 4, s->t, s->x, s->t + dt, R(c, rtol), R(c, atol),
                            s->h_hint, x, &h_next, &n))
        return 1;
    s->x[0] = x[0], s->x[1] = x[1], s->x[2] = x[2], s->x[3] = x[3];
    s->h_hint = h_next;
    s->t += dt;
    s->n_steps += n;
    write(c);
    return 0;
}
