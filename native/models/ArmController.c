/* ArmController: the finite-horizon predictive law of the two-link arm (Section 3.2).
 *
 * Law (11) for cost (10), or (23) with integral action for cost (22):
 *     u = -M(x) P^-1 (alpha_0 e0 + alpha_1 e1 + alpha_2 e2 + alpha_3 r),
 *     P = alpha_3 + M R M,  r = f(x) - q_ddot_ref,  f = -M^-1 (C q_dot + G)   (32),
 * saturated per joint; x is the Gauthier observer's estimate (33)-(34) (RK4 in
 * observer_substeps steps per sample, y between samples the line through the last two
 * measurements or, with observer_cubic, the cubic through the last four) or the
 * measurement. Sampled at t_k = t_start + k Ts, direct feedthrough at a sample instant,
 * zero-order hold in between: fmu_src/ArmController.py and taylor_npc.control.controllers. */
#include <math.h>

#include "npc_fmu.h"

static int arm_parameters(npc_instance *c, npc_arm_parameters *p) {
    p->m1 = R(c, m1), p->m2 = R(c, m2), p->l1 = R(c, l1), p->l2 = R(c, l2);
    p->lc1 = R(c, lc1), p->lc2 = R(c, lc2), p->I1 = R(c, I1), p->I2 = R(c, I2);
    p->g = R(c, g);
    p->delta_m2 = p->delta_l2 = p->delta_I2 = p->f_v = p->f_c = 0.0; /* nominal() */
    p->coulomb_width = 0.01;
    return npc_arm_check(c, p);
}

/* as_weight(definite): a diagonal weight entry of the FMU, named as the variable */
static int weight(npc_instance *c, const char *name, double v, int definite) {
    if (!isfinite(v)) return npc_fail(c, "%s has a non-finite entry (%.17g)", name, v);
    if (definite && !(v > 0.0))
        return npc_fail(c, "%s must be > 0 (positive definite weight), got %.17g", name, v);
    if (!definite && !(v >= 0.0))
        return npc_fail(c, "%s must be >= 0 (positive semi-definite weight), got %.17g", name, v);
    return 0;
}

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    npc_arm_parameters p;
    double Q1[2], Q2[2], Q0[2];
    int integral = B(c, integral);
    if (npc_require_positive(c, "h", R(c, h))) return 1;
    if (weight(c, "Q1_11", R(c, Q1_11), 1) || weight(c, "Q1_22", R(c, Q1_22), 1) ||
        weight(c, "Q2_11", R(c, Q2_11), 1) || weight(c, "Q2_22", R(c, Q2_22), 1) ||
        weight(c, "R_11", R(c, R_11), 0) || weight(c, "R_22", R(c, R_22), 0))
        return 1;
    if (integral && (weight(c, "Q0_11", R(c, Q0_11), 1) || weight(c, "Q0_22", R(c, Q0_22), 1)))
        return 1;
    if (arm_parameters(c, &p)) return 1;
    if (npc_saturation_init(c, &s->saturation, "tau_max1", R(c, tau_max1), "tau_max2",
                            R(c, tau_max2)))
        return 1;
    if (B(c, observer) && npc_require_positive(c, "theta", R(c, theta))) return 1;
    if (npc_require_finite(c, "q_hat0_1", R(c, q_hat0_1)) ||
        npc_require_finite(c, "q_hat0_2", R(c, q_hat0_2)) ||
        npc_require_finite(c, "q_dot_hat0_1", R(c, q_dot_hat0_1)) ||
        npc_require_finite(c, "q_dot_hat0_2", R(c, q_dot_hat0_2)))
        return 1;
    if (npc_require_positive(c, "Ts", R(c, Ts))) return 1;
    Q1[0] = R(c, Q1_11), Q1[1] = R(c, Q1_22), Q2[0] = R(c, Q2_11), Q2[1] = R(c, Q2_22);
    Q0[0] = R(c, Q0_11), Q0[1] = R(c, Q0_22);
    npc_arm_alphas(R(c, h), Q1, Q2, integral ? Q0 : 0, B(c, printed_alpha), B(c, ping),
                   s->alpha);
    s->R[0] = R(c, R_11), s->R[1] = 0.0, s->R[2] = 0.0, s->R[3] = R(c, R_22);
    npc_arm_model_init(&s->model, &p);
    if (B(c, observer) &&
        (npc_observer_init(c, &s->observer, R(c, theta), R(c, Ts), &p) ||
         npc_observer_options(c, &s->observer, R(c, observer_substeps), B(c, observer_cubic))))
        return 1;
    if (s->k_next == 0) { /* a fresh controller; tuning mid-run keeps the state */
        double x_hat0[4];
        x_hat0[0] = R(c, q_hat0_1), x_hat0[1] = R(c, q_hat0_2);
        x_hat0[2] = R(c, q_dot_hat0_1), x_hat0[3] = R(c, q_dot_hat0_2);
        npc_arm_sampler_reset(&s->ctl, B(c, observer), x_hat0);
    }
    return 0;
}

/* Eq. (11) / (23) at state x (ArmLaw.torque); e0 NULL for law (11). */
static int torque(npc_instance *c, const ModelState *s, const double x[4],
                  const double qr[2], const double qdr[2], const double qddr[2],
                  const double *e0, double tau[2]) {
    const double *a0 = s->alpha[0], *a1 = s->alpha[1], *a2 = s->alpha[2], *a3 = s->alpha[3];
    double M11, M12, M22, b1, b2, det, r1, r2, e11, e12, e21, e22, w1, w2;
    double RM11, RM12, RM21, RM22, P11, P12, P21, P22, dP, y1, y2, u[2];
    npc_arm_terms(&s->model, x, &M11, &M12, &M22, &b1, &b2);
    det = M11 * M22 - M12 * M12;
    if (!(det > 0.0)) return npc_fail(c, "inertia matrix M(q) is singular (det = %g)", det);
    r1 = -(M22 * b1 - M12 * b2) / det - qddr[0]; /* r = f(x) - q_ddot_ref, eq. (32) */
    r2 = -(M11 * b2 - M12 * b1) / det - qddr[1];
    e11 = x[0] - qr[0], e12 = x[1] - qr[1];
    e21 = x[2] - qdr[0], e22 = x[3] - qdr[1];
    w1 = a1[0] * e11 + a1[1] * e12 + a2[0] * e21 + a2[1] * e22 + a3[0] * r1 + a3[1] * r2;
    w2 = a1[2] * e11 + a1[3] * e12 + a2[2] * e21 + a2[3] * e22 + a3[2] * r1 + a3[3] * r2;
    if (e0) { /* Eq. (23) */
        w1 += a0[0] * e0[0] + a0[1] * e0[1];
        w2 += a0[2] * e0[0] + a0[3] * e0[1];
    }
    /* P = alpha_3 + M R M (eq. (11) and P_bar of (23)) */
    RM11 = s->R[0] * M11 + s->R[1] * M12;
    RM12 = s->R[0] * M12 + s->R[1] * M22;
    RM21 = s->R[2] * M11 + s->R[3] * M12;
    RM22 = s->R[2] * M12 + s->R[3] * M22;
    P11 = a3[0] + M11 * RM11 + M12 * RM21;
    P12 = a3[1] + M11 * RM12 + M12 * RM22;
    P21 = a3[2] + M12 * RM11 + M22 * RM21;
    P22 = a3[3] + M12 * RM12 + M22 * RM22;
    dP = P11 * P22 - P12 * P21;
    y1 = (P22 * w1 - P12 * w2) / dP;
    y2 = (P11 * w2 - P21 * w1) / dP;
    u[0] = -(M11 * y1 + M12 * y2); /* u = -M P^-1 (...) */
    u[1] = -(M12 * y1 + M22 * y2);
    if (npc_check_tau(c, "tau", u[0], u[1])) return 1;
    npc_saturate(&s->saturation, u);
    tau[0] = u[0];
    tau[1] = u[1];
    return 0;
}

#include "arm_sampled.h" /* sampling, observer, zero-order hold */
