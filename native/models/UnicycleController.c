/* UnicycleController: the finite-horizon predictive law (30) of the unicycle (28).
 *
 *     U = -(G^T Gamma G + R)^-1 G^T (K e - V_1 Z_ref_dot),
 *     K = h^2/2 Q, Gamma = V_1 = h^3/3 Q  (law (7) with r = (1, 1, 1), f = 0),
 *     G(theta) = [[cos, -d sin], [sin, d cos], [0, 1]]                       (28),
 * saturated per input: taylor_npc.control.law_unicycle and fmu_src/UnicycleController.py. */
#include <math.h>

#include "npc_fmu.h"

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    double Q[3];
    /* h, Q > 0, R >= 0, Ts > 0, the saturations >= 0: the declared ranges, checked by the
     * glue before this runs */
    if (npc_saturation_init(c, &s->saturation, "v_max", R(c, v_max), "w_max", R(c, w_max)))
        return 1;
    Q[0] = R(c, Q_11), Q[1] = R(c, Q_22), Q[2] = R(c, Q_33);
    npc_unicycle_gains(R(c, h), Q, s->K, s->Gamma, s->V1);
    s->R[0] = R(c, R_11), s->R[1] = 0.0, s->R[2] = 0.0, s->R[3] = R(c, R_22);
    return 0;
}

/* UnicycleLaw.control: eq. (30). */
static int control(npc_instance *c, const ModelState *s, const double Z[3],
                   const double Zr[3], const double Zrd[3], double U[2]) {
    const double *K = s->K, *V = s->V1, *A = s->Gamma, *Rw = s->R;
    double e1 = Z[0] - Zr[0], e2 = Z[1] - Zr[1], e3 = Z[2] - Zr[2];
    double co, si, d = R(c, d), g21, g22, w1, w2, w3, a1, a2, a3, b1, b2, b3;
    double H11, H12, H21, H22, rhs0, rhs1, det;
    if (B(c, wrap_angle)) e3 = remainder(e3, 2.0 * 3.141592653589793);
    co = cos(Z[2]), si = sin(Z[2]);
    g21 = -d * si, g22 = d * co; /* G(theta) of (28): g1 = (c, s, 0), g2 = (-d s, d c, 1) */
    /* w = K e - V1 Z_ref_dot  (c_1 = f - x_ref_dot = -Z_ref_dot) */
    w1 = K[0] * e1 + K[1] * e2 + K[2] * e3 - V[0] * Zrd[0] - V[1] * Zrd[1] - V[2] * Zrd[2];
    w2 = K[3] * e1 + K[4] * e2 + K[5] * e3 - V[3] * Zrd[0] - V[4] * Zrd[1] - V[5] * Zrd[2];
    w3 = K[6] * e1 + K[7] * e2 + K[8] * e3 - V[6] * Zrd[0] - V[7] * Zrd[1] - V[8] * Zrd[2];
    /* Gamma G, then H = G^T Gamma G + R */
    a1 = A[0] * co + A[1] * si, a2 = A[3] * co + A[4] * si, a3 = A[6] * co + A[7] * si;
    b1 = A[0] * g21 + A[1] * g22 + A[2];
    b2 = A[3] * g21 + A[4] * g22 + A[5];
    b3 = A[6] * g21 + A[7] * g22 + A[8];
    H11 = co * a1 + si * a2 + Rw[0];
    H12 = co * b1 + si * b2 + Rw[1];
    H21 = g21 * a1 + g22 * a2 + a3 + Rw[2];
    H22 = g21 * b1 + g22 * b2 + b3 + Rw[3];
    rhs0 = co * w1 + si * w2;
    rhs1 = g21 * w1 + g22 * w2 + w3;
    det = H11 * H22 - H12 * H21;
    U[0] = -(H22 * rhs0 - H12 * rhs1) / det;
    U[1] = -(H11 * rhs1 - H21 * rhs0) / det;
    if (npc_check_tau(c, "U", U[0], U[1])) return 1;
    npc_saturate(&s->saturation, U);
    return 0;
}

#include "unicycle_sampled.h" /* sampling, zero-order hold */
