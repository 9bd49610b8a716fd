/* ArmReference: the smoothed step of Section 3.2 through the prefilters, per joint.
 *
 * Set-point r(t) = A (1 - exp(-a t)(1 + a t)) (erratum 2; or the printed
 * (1 - exp(-a t))(1 + a t)), a sum of {1, t, e^-at, t e^-at}; each joint's prefilter
 * w^2 / (s^2 + 2 xi w s + w^2). Generator and prefilters form one linear system
 * X' = A X, evaluated exactly: X(t + dt) = expm(A dt) X(t), q_ref, q_dot_ref from X and
 * q_ddot_ref from A X. taylor_npc.control.references.ArmReference and its evaluator. */
#include <math.h>
#include <string.h>

#include "npc_fmu.h"

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    double a = R(c, a), amplitude = R(c, amplitude), w[2];
    /* STEP_READINGS: coefficients of r on [1, t, e^-at, t e^-at] per unit amplitude */
    double c1 = B(c, printed_reading) ? 1.0 : 0.0;
    int j, k;
    if (npc_require_positive(c, "a", a) || npc_require_nonnegative(c, "xi", R(c, xi)) ||
        npc_require_positive(c, "w1", R(c, w1)) || npc_require_positive(c, "w2", R(c, w2)))
        return 1;
    if (!isfinite(amplitude)) return npc_fail(c, "amplitude must be finite, got %.17g", amplitude);
    memset(s, 0, sizeof *s);
    s->A[1 * 8 + 0] = 1.0;                      /* d/dt t = 1 */
    s->A[2 * 8 + 2] = -a;                       /* d/dt e = -a e */
    s->A[3 * 8 + 2] = 1.0, s->A[3 * 8 + 3] = -a; /* d/dt (t e) = e - a t e */
    s->c[0] = amplitude * 1.0, s->c[1] = amplitude * (c1 * a);
    s->c[2] = amplitude * -1.0, s->c[3] = amplitude * (-1.0 * a);
    w[0] = R(c, w1), w[1] = R(c, w2);
    for (j = 0; j < 2; j++) {
        int iq = 4 + 2 * j;
        s->A[iq * 8 + iq + 1] = 1.0;
        for (k = 0; k < 4; k++) s->A[(iq + 1) * 8 + k] = w[j] * w[j] * s->c[k];
        s->A[(iq + 1) * 8 + iq] = -w[j] * w[j]; /* q_ddot = w^2 (r - q) - 2 xi w q_dot */
        s->A[(iq + 1) * 8 + iq + 1] = -2.0 * R(c, xi) * w[j];
    }
    s->X0[0] = 1.0, s->X0[2] = 1.0; /* e^{-a 0} = 1, t e^{-a t} = 0 at t = 0 */
    s->t = 0.0; /* a new evaluator, as the Python adapter builds one */
    memcpy(s->X, s->X0, sizeof s->X);
    return 0;
}

static void propagate(const double *phi, const double *X, double *out) {
    int i, k;
    for (i = 0; i < 8; i++) {
        double v = 0.0;
        for (k = 0; k < 8; k++) v += phi[i * 8 + k] * X[k];
        out[i] = v;
    }
}

/* ArmReferenceEvaluator.at, then the outputs (ArmReference._outputs, setpoint). */
static void evaluate(npc_instance *c, double t) {
    ModelState *s = STATE(c);
    double dt = t - s->t, X[8], M[64], e, Xd5 = 0.0, Xd7 = 0.0;
    int i, k;
    if (dt != 0.0) {
        if (dt > 0.0) {
            const double *phi = 0;
            for (i = 0; i < s->n_cached; i++)
                if (s->dt[i] == dt) phi = s->phi[i];
            if (!phi) { /* the cache only saves time: expm(A dt) is the same either way */
                int slot = s->next_slot;
                for (i = 0; i < 64; i++) M[i] = s->A[i] * dt;
                npc_expm(8, M, s->phi[slot]);
                s->dt[slot] = dt;
                phi = s->phi[slot];
                s->next_slot = (slot + 1) % ARM_REFERENCE_CACHE;
                if (s->n_cached < ARM_REFERENCE_CACHE) s->n_cached++;
            }
            propagate(phi, s->X, X);
        } else {
            double E[64];
            for (i = 0; i < 64; i++) M[i] = s->A[i] * t;
            npc_expm(8, M, E);
            propagate(E, s->X0, X);
        }
        memcpy(s->X, X, sizeof X);
        s->t = t;
    }
    for (k = 0; k < 8; k++) { /* q_ddot_ref = (A X)[5], (A X)[7] */
        Xd5 += s->A[5 * 8 + k] * s->X[k];
        Xd7 += s->A[7 * 8 + k] * s->X[k];
    }
    R(c, q_ref1) = s->X[4], R(c, q_ref2) = s->X[6];
    R(c, q_dot_ref1) = s->X[5], R(c, q_dot_ref2) = s->X[7];
    R(c, q_ddot_ref1) = Xd5, R(c, q_ddot_ref2) = Xd7;
    e = exp(-R(c, a) * t); /* r(t) of Section 3.2 */
    {
        double a = R(c, a), c1 = B(c, printed_reading) ? 1.0 : 0.0;
        R(c, r) = R(c, amplitude) * (1.0 + c1 * a * t + -1.0 * e + -1.0 * a * t * e);
    }
}

#include "reference_evaluated.h" /* initial outputs, the outputs after each step */
