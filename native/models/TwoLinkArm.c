/* TwoLinkArm: the two-link rigid arm (31) with M, C, G of Section 3.2, payload mismatch
 * and viscous + smoothed Coulomb friction (errata 4 and 5), integrated over each
 * communication step by adaptive Dormand-Prince 5(4) with the torque held:
 * taylor_npc.control.arm_model, taylor_npc.control.plant and plants/TwoLinkArm.py. */
#include "npc_fmu.h"

static int rhs(npc_instance *c, const void *context, const double *x, double *dx) {
    const npc_arm_model *m = &STATE(c)->model;
    return npc_arm_rhs(c, m, x, (const double *)context, dx);
}

#define PLANT_STATES 4

static void plant_start(npc_instance *c, double x0[PLANT_STATES]) {
    x0[0] = R(c, q1_0), x0[1] = R(c, q2_0), x0[2] = R(c, q_dot1_0), x0[3] = R(c, q_dot2_0);
}

static void plant_inputs(npc_instance *c, double u[2]) { u[0] = R(c, tau1), u[1] = R(c, tau2); }

static void plant_write(npc_instance *c) {
    const ModelState *s = STATE(c);
    R(c, q1) = s->x[0], R(c, q2) = s->x[1], R(c, q_dot1) = s->x[2], R(c, q_dot2) = s->x[3];
    R(c, n_steps) = (double)s->n_steps;
}

#include "plant_integrated.h" /* reset, initial outputs, the integration over a step */

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    npc_arm_parameters p;
    p.m1 = R(c, m1), p.m2 = R(c, m2), p.l1 = R(c, l1), p.l2 = R(c, l2);
    p.lc1 = R(c, lc1), p.lc2 = R(c, lc2), p.I1 = R(c, I1), p.I2 = R(c, I2), p.g = R(c, g);
    p.delta_m2 = R(c, delta_m2), p.delta_l2 = R(c, delta_l2), p.delta_I2 = R(c, delta_I2);
    p.f_v = R(c, f_v), p.f_c = R(c, f_c), p.coulomb_width = R(c, coulomb_width);
    if (npc_arm_check(c, &p)) return 1; /* what the declared ranges cannot say: m2 + delta_m2 > 0 */
    npc_arm_model_init(&s->model, &p);
    return plant_configured(c);
}
