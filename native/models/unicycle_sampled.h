/* The sampled unicycle controller shared by UnicycleController and KanayamaController
 * (taylor_npc.control.controllers.UnicycleController, fmu_src/UnicycleController.py): sampling
 * at t_k = t_start + k Ts, zero-order hold, no memory but the last error. Included by a
 * model file that defines
 *     static int control(npc_instance *, const ModelState *, const double Z[3],
 *                        const double Zr[3], const double Zrd[3], double U[2]);
 * and a ModelState with the member k_next. */
#ifndef UNICYCLE_SAMPLED_H
#define UNICYCLE_SAMPLED_H

/* UnicycleController.evaluate: (U, e) for the sample now. */
static int evaluate(npc_instance *c, const ModelState *s, double U[2], double e[3]) {
    double Z[3], Zr[3], Zrd[3];
    Z[0] = R(c, x), Z[1] = R(c, y), Z[2] = R(c, theta);
    Zr[0] = R(c, x_ref), Zr[1] = R(c, y_ref), Zr[2] = R(c, theta_ref);
    Zrd[0] = R(c, x_dot_ref), Zrd[1] = R(c, y_dot_ref), Zrd[2] = R(c, theta_dot_ref);
    e[0] = Z[0] - Zr[0], e[1] = Z[1] - Zr[1], e[2] = Z[2] - Zr[2];
    return control(c, s, Z, Zr, Zrd, U);
}

static void write(npc_instance *c, const double U[2], const double e[3]) {
    R(c, v) = U[0], R(c, w) = U[1];
    R(c, e_x) = e[0], R(c, e_y) = e[1], R(c, e_theta) = e[2];
}

void model_initial_outputs(npc_instance *c) {
    STATE(c)->k_next = 0;
}

int model_refresh_outputs(npc_instance *c) {
    ModelState *s = STATE(c);
    double U[2], e[3];
    if (!npc_at_sample(c->x.time, c->x.start_time, s->k_next, R(c, Ts))) return 0;
    if (evaluate(c, s, U, e)) return 1;
    write(c, U, e);
    return 0;
}

int model_advance(npc_instance *c, double t, double dt) {
    ModelState *s = STATE(c);
    double Ts = R(c, Ts), end = npc_sample_end(t, dt, Ts);
    long k_before = s->k_next;
    while (c->x.start_time + (double)s->k_next * Ts < end) {
        double U[2], e[3];
        if (evaluate(c, s, U, e)) {
            s->k_next = k_before;
            return 1;
        }
        write(c, U, e); /* held until the next sample */
        s->k_next++;
    }
    return 0;
}

#endif /* UNICYCLE_SAMPLED_H */
