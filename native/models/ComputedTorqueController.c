/* ComputedTorqueController: computed torque for the two-link arm, the peer of law (11).
 *
 *     tau = M(q) (q_ddot_ref - Ki e0 - Kp e1 - Kd e2) + C(q, q_dot) q_dot + G(q)
 *
 * on the nominal model (Spong, Hutchinson & Vidyasagar 2006, Section 8.3), with the
 * sampling, observer (33) and integral state of ArmController (arm_sampled.h):
 * taylor_npc.peers.computed_torque and fmu_src/ComputedTorqueController.py. */
#include <math.h>

#include "npc_fmu.h"

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    npc_arm_parameters p;
    /* Kp, Kd > 0, Ki >= 0, theta, Ts > 0, the initial estimate finite: the declared
     * ranges, checked by the glue before this runs */
    p.m1 = R(c, m1), p.m2 = R(c, m2), p.l1 = R(c, l1), p.l2 = R(c, l2);
    p.lc1 = R(c, lc1), p.lc2 = R(c, lc2), p.I1 = R(c, I1), p.I2 = R(c, I2), p.g = R(c, g);
    p.delta_m2 = p.delta_l2 = p.delta_I2 = p.f_v = p.f_c = 0.0; /* nominal() */
    p.coulomb_width = 0.01;
    if (npc_arm_check(c, &p)) return 1;
    if (npc_saturation_init(c, &s->saturation, "tau_max1", R(c, tau_max1), "tau_max2",
                            R(c, tau_max2)))
        return 1;
    s->Kp[0] = R(c, Kp_11), s->Kp[1] = 0.0, s->Kp[2] = 0.0, s->Kp[3] = R(c, Kp_22);
    s->Kd[0] = R(c, Kd_11), s->Kd[1] = 0.0, s->Kd[2] = 0.0, s->Kd[3] = R(c, Kd_22);
    s->Ki[0] = R(c, Ki_11), s->Ki[1] = 0.0, s->Ki[2] = 0.0, s->Ki[3] = R(c, Ki_22);
    npc_arm_model_init(&s->model, &p);
    if (B(c, observer) && npc_observer_init(c, &s->observer, R(c, theta), R(c, Ts), &p)) return 1;
    if (s->k_next == 0) {
        double x_hat0[4];
        x_hat0[0] = R(c, q_hat0_1), x_hat0[1] = R(c, q_hat0_2);
        x_hat0[2] = R(c, q_dot_hat0_1), x_hat0[3] = R(c, q_dot_hat0_2);
        npc_arm_sampler_reset(&s->ctl, B(c, observer), x_hat0);
    }
    return 0;
}

/* ComputedTorqueLaw.torque; e0 NULL for the PD law. */
static int torque(npc_instance *c, const ModelState *s, const double x[4],
                  const double qr[2], const double qdr[2], const double qddr[2],
                  const double *e0, double tau[2]) {
    const double *p = s->Kp, *d = s->Kd, *i = s->Ki;
    double M11, M12, M22, b1, b2, e11, e12, e21, e22, v1, v2, u[2];
    npc_arm_terms(&s->model, x, &M11, &M12, &M22, &b1, &b2);
    if (!(M11 * M22 - M12 * M12 > 0.0)) return npc_fail(c, "inertia matrix M(q) is singular");
    e11 = x[0] - qr[0], e12 = x[1] - qr[1];
    e21 = x[2] - qdr[0], e22 = x[3] - qdr[1];
    v1 = qddr[0] - p[0] * e11 - p[1] * e12 - d[0] * e21 - d[1] * e22;
    v2 = qddr[1] - p[2] * e11 - p[3] * e12 - d[2] * e21 - d[3] * e22;
    if (e0) {
        v1 -= i[0] * e0[0] + i[1] * e0[1];
        v2 -= i[2] * e0[0] + i[3] * e0[1];
    }
    u[0] = M11 * v1 + M12 * v2 + b1; /* M v + C q_dot + G */
    u[1] = M12 * v1 + M22 * v2 + b2;
    if (npc_check_tau(c, "tau", u[0], u[1])) return 1;
    npc_saturate(&s->saturation, u);
    tau[0] = u[0];
    tau[1] = u[1];
    return 0;
}

#include "arm_sampled.h" /* sampling, observer, zero-order hold */
