/* The sampled arm controller shared by ArmController and ComputedTorqueController
 * (taylor_npc.control.controllers.ArmController and the adapter fmu_src/ArmController.py):
 * sampling at t_k = t_start + k Ts, the observer (33) or the measured velocities, the
 * integral state, zero-order hold. Included by a model file that defines
 *     static int torque(npc_instance *, const ModelState *, const double x[4],
 *                       const double qr[2], const double qdr[2], const double qddr[2],
 *                       const double *e0, double tau[2]);
 * and a ModelState with the members ctl, k_next, observer. */
#ifndef ARM_SAMPLED_H
#define ARM_SAMPLED_H

/* ArmController.evaluate: (tau, x, e) for the sample now, the state unchanged. */
static int evaluate(npc_instance *c, const ModelState *s, double tau[2], double x[4],
                    double e[4]) {
    double y[4], qr[2], qdr[2], qddr[2];
    y[0] = R(c, q1), y[1] = R(c, q2), y[2] = R(c, q_dot1), y[3] = R(c, q_dot2);
    qr[0] = R(c, q_ref1), qr[1] = R(c, q_ref2);
    qdr[0] = R(c, q_dot_ref1), qdr[1] = R(c, q_dot_ref2);
    qddr[0] = R(c, q_ddot_ref1), qddr[1] = R(c, q_ddot_ref2);
    if (npc_arm_estimate(c, &s->ctl, &s->observer, B(c, observer), R(c, Ts), y, x)) return 1;
    if (torque(c, s, x, qr, qdr, qddr, B(c, integral) ? s->ctl.e0 : 0, tau)) return 1;
    e[0] = x[0] - qr[0], e[1] = x[1] - qr[1], e[2] = x[2] - qdr[0], e[3] = x[3] - qdr[1];
    return 0;
}

static void write(npc_instance *c, const double tau[2], const double x[4], const double e[4],
                  const double e0[2]) {
    R(c, tau1) = tau[0], R(c, tau2) = tau[1];
    R(c, q_hat1) = x[0], R(c, q_hat2) = x[1], R(c, q_dot_hat1) = x[2], R(c, q_dot_hat2) = x[3];
    R(c, e1_1) = e[0], R(c, e1_2) = e[1], R(c, e2_1) = e[2], R(c, e2_2) = e[3];
    R(c, e0_1) = e0[0], R(c, e0_2) = e0[1];
}

void model_initial_outputs(npc_instance *c) {
    ModelState *s = STATE(c);
    double x_hat0[4];
    x_hat0[0] = R(c, q_hat0_1), x_hat0[1] = R(c, q_hat0_2);
    x_hat0[2] = R(c, q_dot_hat0_1), x_hat0[3] = R(c, q_dot_hat0_2);
    npc_arm_sampler_reset(&s->ctl, B(c, observer), x_hat0);
    s->k_next = 0;
}

int model_refresh_outputs(npc_instance *c) {
    ModelState *s = STATE(c);
    double tau[2], x[4], e[4];
    if (!npc_at_sample(c->x.time, c->x.start_time, s->k_next, R(c, Ts))) return 0;
    if (evaluate(c, s, tau, x, e)) return 1;
    write(c, tau, x, e, s->ctl.e0);
    return 0;
}

int model_advance(npc_instance *c, double t, double dt) {
    ModelState *s = STATE(c);
    double Ts = R(c, Ts), end = npc_sample_end(t, dt, Ts);
    npc_arm_sampler before = s->ctl;
    long k_before = s->k_next;
    double y[4];
    y[0] = R(c, q1), y[1] = R(c, q2), y[2] = R(c, q_dot1), y[3] = R(c, q_dot2);
    while (c->x.start_time + (double)s->k_next * Ts < end) {
        double tau[2], x[4], e[4];
        if (evaluate(c, s, tau, x, e)) {
            s->ctl = before; /* a failed step leaves no trace */
            s->k_next = k_before;
            return 1;
        }
        write(c, tau, x, e, s->ctl.e0); /* held until the next sample */
        npc_arm_commit(&s->ctl, B(c, observer), B(c, integral), Ts, y, tau, x, e);
        s->k_next++;
    }
    return 0;
}

#endif /* ARM_SAMPLED_H */
