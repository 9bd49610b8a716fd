/* The C twin of the taylor_npc core numerics; see npc_core.h.
 *
 * Reference: Hedjar, Toumi, Boucher, Dumur (2005), Int. J. Appl. Math. Comput. Sci.
 * 15(4); equation numbers are the paper's (errata: /work/shared/paper/README.md). */
#include <math.h>
#include <string.h>

#include "npc_core.h"

/* ======================================================== arm_model.py */

int npc_arm_check(npc_instance *c, const npc_arm_parameters *p) {
    /* ArmParameters.__post_init__, with the FMU variable names */
    if (!(p->m1 > 0.0 && isfinite(p->m1))) return npc_fail(c, "m1 must be a finite number > 0, got %.17g", p->m1);
    if (!(p->l1 > 0.0 && isfinite(p->l1))) return npc_fail(c, "l1 must be a finite number > 0, got %.17g", p->l1);
    if (!(p->l2 > 0.0 && isfinite(p->l2))) return npc_fail(c, "l2 must be a finite number > 0, got %.17g", p->l2);
    if (!(p->lc1 > 0.0 && isfinite(p->lc1))) return npc_fail(c, "lc1 must be a finite number > 0, got %.17g", p->lc1);
    if (!(p->g > 0.0 && isfinite(p->g))) return npc_fail(c, "g must be a finite number > 0, got %.17g", p->g);
    if (!(p->coulomb_width > 0.0 && isfinite(p->coulomb_width)))
        return npc_fail(c, "coulomb_width must be a finite number > 0, got %.17g", p->coulomb_width);
    if (!(p->lc2 >= 0.0 && isfinite(p->lc2))) return npc_fail(c, "lc2 must be a finite number >= 0, got %.17g", p->lc2);
    if (!(p->I1 >= 0.0 && isfinite(p->I1))) return npc_fail(c, "I1 must be a finite number >= 0, got %.17g", p->I1);
    if (!(p->I2 >= 0.0 && isfinite(p->I2))) return npc_fail(c, "I2 must be a finite number >= 0, got %.17g", p->I2);
    if (!(p->f_v >= 0.0 && isfinite(p->f_v))) return npc_fail(c, "f_v must be a finite number >= 0, got %.17g", p->f_v);
    if (!(p->f_c >= 0.0 && isfinite(p->f_c))) return npc_fail(c, "f_c must be a finite number >= 0, got %.17g", p->f_c);
    if (!isfinite(p->delta_m2)) return npc_fail(c, "delta_m2 must be finite, got %.17g", p->delta_m2);
    if (!isfinite(p->delta_l2)) return npc_fail(c, "delta_l2 must be finite, got %.17g", p->delta_l2);
    if (!isfinite(p->delta_I2)) return npc_fail(c, "delta_I2 must be finite, got %.17g", p->delta_I2);
    if (!(p->m2 + p->delta_m2 > 0.0 && isfinite(p->m2)))
        return npc_fail(c, "m2 + delta_m2 must be > 0, got %.17g", p->m2 + p->delta_m2);
    if (!(p->I2 + p->delta_I2 >= 0.0))
        return npc_fail(c, "I2 + delta_I2 must be >= 0, got %.17g", p->I2 + p->delta_I2);
    return 0;
}

void npc_arm_model_init(npc_arm_model *m, const npc_arm_parameters *p) {
    double m2 = p->m2 + p->delta_m2;          /* m2_eff */
    double lc2 = p->lc2 + 0.5 * p->delta_l2;  /* lc2_eff: erratum 5, uniform link */
    double I2 = p->I2 + p->delta_I2;          /* I2_eff */
    m->k1 = p->m1 * pow(p->lc1, 2) + m2 * pow(lc2, 2) + m2 * pow(p->l1, 2) + p->I1 + I2;
    m->k2 = m2 * p->l1 * lc2;
    m->k3 = m2 * pow(lc2, 2) + I2;
    m->g1 = (p->m1 * p->lc1 + m2 * p->l1) * p->g;
    m->g2 = m2 * lc2 * p->g;
    m->f_v = p->f_v;
    m->f_c = p->f_c;
    m->width = p->coulomb_width;
}

/* ArmModel.terms: M(q) of Section 3.2 and b = C(q, q_dot) q_dot + G(q). */
void npc_arm_terms(const npc_arm_model *m, const double x[4], double *M11, double *M12,
                   double *M22, double *b1, double *b2) {
    double q1 = x[0], q2 = x[1], qd1 = x[2], qd2 = x[3];
    double c2 = cos(q2);
    double hs = m->k2 * sin(q2);
    double c12 = cos(q1 + q2);
    *M11 = m->k1 + 2.0 * m->k2 * c2;
    *M12 = m->k3 + m->k2 * c2;
    *M22 = m->k3;
    /* C11 = -h qd2, C12 = -h (qd1 + qd2), C21 = h qd1, C22 = 0 */
    *b1 = -hs * (2.0 * qd1 * qd2 + qd2 * qd2) + m->g1 * cos(q1) + m->g2 * c12;
    *b2 = hs * qd1 * qd1 + m->g2 * c12;
}

/* ArmModel.rhs: eq. (31) solved for q_ddot, M q_ddot = tau - C q_dot - G - F_r. */
int npc_arm_rhs(npc_instance *c, const npc_arm_model *m, const double x[4],
                const double tau[2], double dx[4]) {
    double M11, M12, M22, b1, b2, det, r1, r2;
    npc_arm_terms(m, x, &M11, &M12, &M22, &b1, &b2);
    if (m->f_v != 0.0 || m->f_c != 0.0) { /* erratum 4: viscous + smoothed Coulomb */
        double w = m->width;
        b1 += m->f_v * x[2] + m->f_c * tanh(x[2] / w);
        b2 += m->f_v * x[3] + m->f_c * tanh(x[3] / w);
    }
    det = M11 * M22 - M12 * M12;
    if (!(det > 0.0)) {
        if (isnan(det))
            return npc_fail(c, "arm state became non-finite (q = [%.17g, %.17g]): the plant "
                            "diverged", x[0], x[1]);
        return npc_fail(c, "inertia matrix M(q) is singular (det = %g)", det);
    }
    r1 = tau[0] - b1;
    r2 = tau[1] - b2;
    dx[0] = x[2];
    dx[1] = x[3];
    dx[2] = (M22 * r1 - M12 * r2) / det;
    dx[3] = (M11 * r2 - M12 * r1) / det;
    return 0;
}

/* ============================================================ gains.py */

/* The horizon integrals of gains.py in closed form: coef * h^power as Monomial(h). */
static double mono(double coef, int power, double h) { return coef * pow(h, power); }

void npc_arm_alphas(double h, const double Q1[2], const double Q2[2], const double *Q0,
                    int printed, int ping, double alpha[4][4]) {
    /* per alpha_k: the Q0, Q1 and Q2 parts (gains.arm_coefficients, integral_coefficients) */
    double c0[4], c1[4], c2[4];
    int k, j;
    if (!Q0) { /* Eq. (11): alpha_1 = h^3/6 Q1, alpha_2 = h^4/8 (Q1 + 2 Q2),
                  alpha_3 = h^5/20 (Q1 + 4 Q2); Ping: the integrands at T = h */
        c1[0] = 0.0;
        c2[0] = 0.0;
        if (!ping) {
            c1[1] = mono(1.0 / 6.0, 3, h), c2[1] = 0.0;
            c1[2] = mono(1.0 / 8.0, 4, h), c2[2] = mono(1.0 / 4.0, 4, h);
            c1[3] = mono(1.0 / 20.0, 5, h), c2[3] = mono(1.0 / 5.0, 5, h);
        } else {
            c1[1] = mono(1.0 / 2.0, 2, h), c2[1] = 0.0;
            c1[2] = mono(1.0 / 2.0, 3, h), c2[2] = mono(1.0, 3, h);
            c1[3] = mono(1.0 / 4.0, 4, h), c2[3] = mono(1.0, 4, h);
        }
        for (j = 0; j < 4; j++) alpha[0][j] = 0.0;
        for (k = 1; k < 4; k++) {
            alpha[k][0] = c1[k] * Q1[0] + c2[k] * Q2[0];
            alpha[k][1] = c1[k] * 0.0 + c2[k] * 0.0;
            alpha[k][2] = c1[k] * 0.0 + c2[k] * 0.0;
            alpha[k][3] = c1[k] * Q1[1] + c2[k] * Q2[1];
        }
        return;
    }
    if (!ping) { /* Eq. (23), exact minimiser of (22) (erratum 1) */
        c0[0] = mono(1.0 / 24.0, 4, h), c1[0] = 0.0, c2[0] = 0.0;
        c0[1] = mono(1.0 / 30.0, 5, h), c1[1] = mono(1.0 / 6.0, 3, h), c2[1] = 0.0;
        c0[2] = mono(1.0 / 72.0, 6, h), c1[2] = mono(1.0 / 8.0, 4, h), c2[2] = mono(1.0 / 4.0, 4, h);
        c0[3] = mono(1.0 / 252.0, 7, h), c1[3] = mono(1.0 / 20.0, 5, h), c2[3] = mono(1.0 / 5.0, 5, h);
        if (printed) { /* the Q0 parts as printed in (23): gains.PRINTED_INTEGRAL_Q0 */
            c0[0] = mono(1.0 / 12.0, 4, h);
            c0[1] = mono(1.0 / 15.0, 5, h);
            c0[2] = mono(1.0 / 36.0, 6, h);
            c0[3] = mono(1.0 / 63.0, 7, h);
        }
    } else {
        c0[0] = mono(1.0 / 6.0, 3, h), c1[0] = 0.0, c2[0] = 0.0;
        c0[1] = mono(1.0 / 6.0, 4, h), c1[1] = mono(1.0 / 2.0, 2, h), c2[1] = 0.0;
        c0[2] = mono(1.0 / 12.0, 5, h), c1[2] = mono(1.0 / 2.0, 3, h), c2[2] = mono(1.0, 3, h);
        c0[3] = mono(1.0 / 36.0, 6, h), c1[3] = mono(1.0 / 4.0, 4, h), c2[3] = mono(1.0, 4, h);
    }
    for (k = 0; k < 4; k++) { /* alpha_k = c0 Q0 + c1 Q1 + c2 Q2, eq. (23) */
        alpha[k][0] = c0[k] * Q0[0] + c1[k] * Q1[0] + c2[k] * Q2[0];
        alpha[k][1] = c0[k] * 0.0 + c1[k] * 0.0 + c2[k] * 0.0;
        alpha[k][2] = c0[k] * 0.0 + c1[k] * 0.0 + c2[k] * 0.0;
        alpha[k][3] = c0[k] * Q0[1] + c1[k] * Q1[1] + c2[k] * Q2[1];
    }
}

void npc_unicycle_gains(double h, const double Q[3], double K[9], double Gamma[9],
                        double V1[9]) {
    /* gains.general_gains with Lambda = diag(T): K = h^2/2 Q, Gamma = V_1 = h^3/3 Q */
    int i, j;
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) {
            double q = i == j ? Q[i] : 0.0;
            K[3 * i + j] = mono(1.0 / 2.0, 2, h) * q;
            Gamma[3 * i + j] = mono(1.0 / 3.0, 3, h) * q;
            V1[3 * i + j] = mono(1.0 / 3.0, 3, h) * q;
        }
}

/* ========================================================= observer.py */

int npc_observer_init(npc_instance *c, npc_observer *o, double theta, double Ts,
                      const npc_arm_parameters *nominal) {
    /* Eq. (34): theta S + A^T S + S A = C^T C per joint has
     * S = [[1/theta, -1/theta^2], [-1/theta^2, 2/theta^3]], so S^-1 C^T = [2 theta, theta^2] */
    double n = ceil(theta * Ts / 0.25); /* RK4 sub-steps with theta dt <= 0.25 */
    if (!(n <= NPC_MAX_OBSERVER_SUBSTEPS))
        return npc_fail(c, "theta * Ts = %.17g needs %.17g observer sub-steps per sample, more "
                        "than %d", theta * Ts, n, NPC_MAX_OBSERVER_SUBSTEPS);
    o->L1 = 2.0 * theta;
    o->L2 = theta * theta;
    o->substeps = n < 1.0 ? 1 : (int)n;
    o->cubic = 0;
    npc_arm_model_init(&o->model, nominal);
    return 0;
}

int npc_observer_options(npc_instance *c, npc_observer *o, double substeps, int cubic) {
    if (!(substeps >= 0.0 && substeps == floor(substeps)))
        return npc_fail(c, "observer_substeps must be an integer >= 0, got %.17g", substeps);
    /* the core has no bound; here the count must fit an int and a step must end */
    if (!(substeps <= NPC_MAX_OBSERVER_SUBSTEPS))
        return npc_fail(c, "observer_substeps = %.17g is more than %d", substeps,
                        NPC_MAX_OBSERVER_SUBSTEPS);
    if (substeps > 0.0) o->substeps = (int)substeps;
    o->cubic = cubic != 0;
    return 0;
}

void npc_observer_polynomial(const double y_hist[][2], int n, int cubic, double p[2][4]) {
    int j;
    for (j = 0; j < 2; j++) {
        if (cubic && n >= 4) { /* Lagrange cubic on the nodes u = -2, -1, 0, 1, monomial form */
            double ym2 = y_hist[n - 4][j], ym1 = y_hist[n - 3][j];
            double y0 = y_hist[n - 2][j], y1 = y_hist[n - 1][j];
            p[j][0] = y0;
            p[j][1] = ym2 / 6.0 - ym1 + 0.5 * y0 + y1 / 3.0;
            p[j][2] = 0.5 * ym1 - y0 + 0.5 * y1;
            p[j][3] = -ym2 / 6.0 + 0.5 * ym1 - 0.5 * y0 + y1 / 6.0;
        } else { /* the line through the last two (the cubic's start, too) */
            double y0 = y_hist[n - 2][j], y1 = y_hist[n - 1][j];
            p[j][0] = y0;
            p[j][1] = y1 - y0;
            p[j][2] = 0.0;
            p[j][3] = 0.0;
        }
    }
}

/* GauthierObserver.rhs: eq. (33) with the correction sign of erratum 3. */
static int observer_rhs(npc_instance *c, const npc_observer *o, const double x[4],
                        const double y[2], const double tau[2], double dx[4]) {
    double M11, M12, M22, b1, b2, det, r1, r2, d1, d2;
    npc_arm_terms(&o->model, x, &M11, &M12, &M22, &b1, &b2);
    det = M11 * M22 - M12 * M12;
    if (!(det > 0.0)) {
        if (isnan(det))
            return npc_fail(c, "observer estimate became non-finite (q_hat = [%.17g, %.17g])",
                            x[0], x[1]);
        return npc_fail(c, "inertia matrix M(q_hat) is singular (det = %g)", det);
    }
    r1 = tau[0] - b1; /* f + P tau = M^-1 (tau - C q_dot - G) */
    r2 = tau[1] - b2;
    d1 = y[0] - x[0];
    d2 = y[1] - x[1];
    dx[0] = x[2] + o->L1 * d1; /* Eq. (33) */
    dx[1] = x[3] + o->L1 * d2;
    dx[2] = (M22 * r1 - M12 * r2) / det + o->L2 * d1;
    dx[3] = (M11 * r2 - M12 * r1) / det + o->L2 * d2;
    return 0;
}

/* measurement_polynomial's y(u), Horner as the core evaluates it */
static void y_at(const double p[2][4], double u, double y[2]) {
    y[0] = p[0][0] + u * (p[0][1] + u * (p[0][2] + u * p[0][3]));
    y[1] = p[1][0] + u * (p[1][1] + u * (p[1][2] + u * p[1][3]));
}

/* GauthierObserver.advance_polynomial: RK4 over dt in o->substeps steps, tau held,
 * y(u) the polynomial p with u = t / dt. */
int npc_observer_advance(npc_instance *c, const npc_observer *o, const double x_hat[4],
                         const double p[2][4], const double tau[2], double dt,
                         double x_out[4]) {
    int n = o->substeps, j, i;
    double hstep = dt / n;
    double half = 0.5 * hstep, sixth = hstep / 6.0, inv = 1.0 / n;
    double x[4], k[4], b[4], cc[4], d[4], t[4], ya[2], ym[2], yb[2];
    for (i = 0; i < 4; i++) x[i] = x_hat[i];
    for (j = 0; j < n; j++) {
        y_at(p, j * inv, ya);
        y_at(p, (j + 0.5) * inv, ym);
        y_at(p, (j + 1) * inv, yb);
        if (observer_rhs(c, o, x, ya, tau, k)) return 1;
        for (i = 0; i < 4; i++) t[i] = x[i] + half * k[i];
        if (observer_rhs(c, o, t, ym, tau, b)) return 1;
        for (i = 0; i < 4; i++) t[i] = x[i] + half * b[i];
        if (observer_rhs(c, o, t, ym, tau, cc)) return 1;
        for (i = 0; i < 4; i++) t[i] = x[i] + hstep * cc[i];
        if (observer_rhs(c, o, t, yb, tau, d)) return 1;
        for (i = 0; i < 4; i++) x[i] += sixth * (k[i] + 2.0 * b[i] + 2.0 * cc[i] + d[i]);
    }
    for (i = 0; i < 4; i++) x_out[i] = x[i];
    return 0;
}

/* ====================================================== controllers.py */

void npc_arm_sampler_reset(npc_arm_sampler *s, int observer, const double x_hat0[4]) {
    int i;
    memset(s, 0, sizeof *s);
    for (i = 0; i < 4; i++) s->x_hat[i] = observer ? x_hat0[i] : 0.0;
}

int npc_arm_estimate(npc_instance *c, const npc_arm_sampler *s, const npc_observer *o,
                     int observer, double Ts, const double y[4], double x[4]) {
    double hist[NPC_Y_HISTORY + 1][2], p[2][4];
    int i;
    if (!observer) {
        for (i = 0; i < 4; i++) x[i] = y[i];
        return 0;
    }
    if (s->n_hist == 0) {
        for (i = 0; i < 4; i++) x[i] = s->x_hat[i];
        return 0;
    }
    /* (33) integrated over the last period up to this measurement (docs/derivation.md) */
    for (i = 0; i < s->n_hist; i++) {
        hist[i][0] = s->y_hist[i][0];
        hist[i][1] = s->y_hist[i][1];
    }
    hist[s->n_hist][0] = y[0];
    hist[s->n_hist][1] = y[1];
    npc_observer_polynomial((const double(*)[2])hist, s->n_hist + 1, o->cubic, p);
    return npc_observer_advance(c, o, s->x_hat, (const double(*)[4])p, s->tau_prev, Ts, x);
}

void npc_arm_commit(npc_arm_sampler *s, int observer, int integral, double Ts,
                    const double y[4], const double tau[2], const double x[4],
                    const double e[4]) {
    int i;
    for (i = 0; i < 4; i++) {
        s->x_hat[i] = x[i];
        s->e[i] = e[i];
    }
    if (integral) { /* rectangle rule on the measured position error (y - x) + e1 */
        s->e0[0] = s->e0[0] + Ts * (y[0] - x[0] + e[0]);
        s->e0[1] = s->e0[1] + Ts * (y[1] - x[1] + e[1]);
    }
    if (observer) { /* keep the last NPC_Y_HISTORY measurements, oldest first */
        if (s->n_hist == NPC_Y_HISTORY) {
            for (i = 1; i < NPC_Y_HISTORY; i++) {
                s->y_hist[i - 1][0] = s->y_hist[i][0];
                s->y_hist[i - 1][1] = s->y_hist[i][1];
            }
            s->n_hist--;
        }
        s->y_hist[s->n_hist][0] = y[0];
        s->y_hist[s->n_hist][1] = y[1];
        s->n_hist++;
    }
    s->tau_prev[0] = tau[0];
    s->tau_prev[1] = tau[1];
}

int npc_check_tau(npc_instance *c, const char *name, double u1, double u2) {
    if (!isfinite(u1)) return npc_fail(c, "%s[0] is not finite (%.17g)", name, u1);
    if (!isfinite(u2)) return npc_fail(c, "%s[1] is not finite (%.17g)", name, u2);
    return 0;
}

/* ============================================================ limits.py */

int npc_saturation_init(npc_instance *c, npc_saturation *s, const char *name1,
                        double v1, const char *name2, double v2) {
    /* the adapters' mapping: (0, 0) no limit at all; 0 in one entry: no limit there */
    double v[2];
    const char *names[2];
    int i;
    v[0] = v1, v[1] = v2, names[0] = name1, names[1] = name2;
    s->active = 0;
    s->u_max[0] = s->u_max[1] = HUGE_VAL;
    if (v1 == 0.0 && v2 == 0.0) return 0;
    for (i = 0; i < 2; i++) {
        double lim = v[i] == 0.0 ? HUGE_VAL : v[i];
        if (!(lim > 0.0))
            return npc_fail(c, "%s must be > 0 (or 0 for no limit), got %.17g", names[i], v[i]);
        s->u_max[i] = lim;
    }
    s->active = !(isinf(s->u_max[0]) && isinf(s->u_max[1]));
    return 0;
}

void npc_saturate(const npc_saturation *s, double u[2]) {
    int i;
    if (!s->active) return;
    for (i = 0; i < 2; i++) {
        double lim = s->u_max[i];
        double v = u[i] < lim ? u[i] : lim;   /* min(lim, u) */
        u[i] = -lim > v ? -lim : v;           /* max(-lim, .) */
    }
}

/* ======================================== npc_fmu_adapter.SampledSlave */

int npc_at_sample(double time, double start_time, long k_next, double Ts) {
    return fabs(time - (start_time + (double)k_next * Ts)) <= NPC_SAMPLE_TOLERANCE * Ts;
}

double npc_sample_end(double t, double dt, double Ts) {
    return t + dt - NPC_SAMPLE_TOLERANCE * Ts;
}

/* ======================================================= integrators.py */

/* Dormand-Prince 5(4) tableau (Hairer, Norsett & Wanner, Solving ODEs I, II.4). */
#define A21 (1.0 / 5.0)
#define A31 (3.0 / 40.0)
#define A32 (9.0 / 40.0)
#define A41 (44.0 / 45.0)
#define A42 (-56.0 / 15.0)
#define A43 (32.0 / 9.0)
#define A51 (19372.0 / 6561.0)
#define A52 (-25360.0 / 2187.0)
#define A53 (64448.0 / 6561.0)
#define A54 (-212.0 / 729.0)
#define A61 (9017.0 / 3168.0)
#define A62 (-355.0 / 33.0)
#define A63 (46732.0 / 5247.0)
#define A64 (49.0 / 176.0)
#define A65 (-5103.0 / 18656.0)
#define B1 (35.0 / 384.0)
#define B3 (500.0 / 1113.0)
#define B4 (125.0 / 192.0)
#define B5 (-2187.0 / 6784.0)
#define B6 (11.0 / 84.0)
#define E1 (71.0 / 57600.0)
#define E3 (-71.0 / 16695.0)
#define E4 (71.0 / 1920.0)
#define E5 (-17253.0 / 339200.0)
#define E6 (22.0 / 525.0)
#define E7 (-1.0 / 40.0)

#define DOPRI_MAX_STEPS 100000L
#define DOPRI_BOUND 1e8

int npc_dopri5_interval(npc_instance *c, npc_rhs fun, const void *context, int n, double t0,
                        const double *y0, double t1, double rtol, double atol, double h_try,
                        double *y1, double *h_next_out, long *n_steps) {
    double y[NPC_MAX_STATES], yn[NPC_MAX_STATES], tmp[NPC_MAX_STATES];
    double k1[NPC_MAX_STATES], k2[NPC_MAX_STATES], k3[NPC_MAX_STATES], k4[NPC_MAX_STATES];
    double k5[NPC_MAX_STATES], k6[NPC_MAX_STATES], k7[NPC_MAX_STATES];
    double t = t0, span = t1 - t0, h, h_next, h_full, err2, err;
    long steps = 0;
    int i, last;
    for (i = 0; i < n; i++) y[i] = y0[i];
    h = h_try > 0.0 ? (span < h_try ? span : h_try) : span;
    if (fun(c, context, y, k1)) return 1;
    h_next = h;
    while (t < t1) {
        if (steps >= DOPRI_MAX_STEPS)
            return npc_fail(c, "integrator took more than %ld steps at t = %g", DOPRI_MAX_STEPS, t);
        h_full = h;
        last = t + h >= t1 - 1e-12 * span;
        if (last) h = t1 - t;
        for (i = 0; i < n; i++) tmp[i] = y[i] + h * (A21 * k1[i]);
        if (fun(c, context, tmp, k2)) return 1;
        for (i = 0; i < n; i++) tmp[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i]);
        if (fun(c, context, tmp, k3)) return 1;
        for (i = 0; i < n; i++) tmp[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        if (fun(c, context, tmp, k4)) return 1;
        for (i = 0; i < n; i++)
            tmp[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        if (fun(c, context, tmp, k5)) return 1;
        for (i = 0; i < n; i++)
            tmp[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] +
                                 A65 * k5[i]);
        if (fun(c, context, tmp, k6)) return 1;
        for (i = 0; i < n; i++)
            yn[i] = y[i] + h * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
        if (fun(c, context, yn, k7)) return 1;
        err2 = 0.0;
        for (i = 0; i < n; i++) {
            double e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] +
                            E7 * k7[i]);
            double a = fabs(y[i]), an = fabs(yn[i]);
            double sc = atol + rtol * (an > a ? an : a);
            err2 += pow(e / sc, 2);
        }
        err = sqrt(err2 / n);
        if (!isfinite(err)) return npc_fail(c, "plant state became non-finite at t = %g", t);
        if (err <= 1.0) {
            double factor, biggest = 0.0;
            t = last ? t1 : t + h;
            for (i = 0; i < n; i++) {
                y[i] = yn[i];
                k1[i] = k7[i];
                if (fabs(y[i]) > biggest) biggest = fabs(y[i]);
            }
            steps++;
            if (biggest > DOPRI_BOUND)
                return npc_fail(c, "plant state exceeded %g at t = %g", DOPRI_BOUND, t);
            factor = err == 0.0 ? 5.0 : 0.9 * pow(err, -0.2);
            if (factor > 5.0) factor = 5.0;
            if (last) h_next = h * factor < h_full ? h * factor : h_full;
            else h *= factor;
        } else {
            double factor = 0.9 * pow(err, -0.2);
            h *= factor > 0.2 ? factor : 0.2;
            if (h < 1e-14 * (fabs(t) > 1.0 ? fabs(t) : 1.0))
                return npc_fail(c, "integrator step size underflow at t = %g", t);
        }
    }
    for (i = 0; i < n; i++) y1[i] = y[i];
    *h_next_out = h_next;
    *n_steps = steps;
    return 0;
}

/* ========================================================= expm (references.py) */

#define NMAX 8

static void matmul(int n, const double *A, const double *B, double *C) {
    int i, j, k;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            double s = 0.0;
            for (k = 0; k < n; k++) s += A[i * n + k] * B[k * n + j];
            C[i * n + j] = s;
        }
}

static double norm1(int n, const double *A) {
    double best = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {
        double s = 0.0;
        for (i = 0; i < n; i++) s += fabs(A[i * n + j]);
        if (s > best) best = s;
    }
    return best;
}

/* Solve P X = Q (n x n, row-major) by Gaussian elimination with partial pivoting. */
static void solve(int n, double *P, double *Q) {
    int i, j, k;
    for (k = 0; k < n; k++) {
        int p = k;
        for (i = k + 1; i < n; i++)
            if (fabs(P[i * n + k]) > fabs(P[p * n + k])) p = i;
        if (p != k)
            for (j = 0; j < n; j++) {
                double t = P[k * n + j];
                P[k * n + j] = P[p * n + j];
                P[p * n + j] = t;
                t = Q[k * n + j];
                Q[k * n + j] = Q[p * n + j];
                Q[p * n + j] = t;
            }
        for (i = k + 1; i < n; i++) {
            double f = P[i * n + k] / P[k * n + k];
            if (f == 0.0) continue;
            for (j = k; j < n; j++) P[i * n + j] -= f * P[k * n + j];
            for (j = 0; j < n; j++) Q[i * n + j] -= f * Q[k * n + j];
        }
    }
    for (k = n - 1; k >= 0; k--)
        for (j = 0; j < n; j++) {
            double s = Q[k * n + j];
            for (i = k + 1; i < n; i++) s -= P[k * n + i] * Q[i * n + j];
            Q[k * n + j] = s / P[k * n + k];
        }
}

void npc_expm(int n, const double *A_in, double *E) {
    /* Higham (2005), SIAM J. Matrix Anal. Appl. 26(4), Algorithm 2.3 */
    static const double theta[5] = {1.495585217958292e-2, 2.539398330063230e-1,
                                    9.504178996162932e-1, 2.097847961257068e0,
                                    5.371920351148152e0};
    static const int orders[5] = {3, 5, 7, 9, 13};
    static const double b[5][14] = {
        {120.0, 60.0, 12.0, 1.0},
        {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0},
        {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0},
        {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
         110880.0, 3960.0, 90.0, 1.0},
        {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
         1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
         33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0}};
    double A[NMAX * NMAX] = {0}, P[7][NMAX * NMAX] = {{0}}, U[NMAX * NMAX] = {0};
    double V[NMAX * NMAX] = {0}, W[NMAX * NMAX] = {0}, T[NMAX * NMAX] = {0};
    int nn = n * n, i, j, s = 0, which = 4, m;
    double nrm = norm1(n, A_in);
    for (i = 0; i < nn; i++) A[i] = A_in[i];
    /* Always degree 13, as taylor_npc.control.matrix_exp: the result is then homogeneous
     * in a coupling block (the references' state exactly linear in the amplitude). */
    if (nrm > theta[4]) {
        s = (int)ceil(log2(nrm / theta[4]));
        if (s < 0) s = 0;
        for (i = 0; i < nn; i++) A[i] = ldexp(A[i], -s);
    }
    m = orders[which];
    /* P[k] = A^(2k), k = 0..3 (P[0] = I) */
    for (i = 0; i < nn; i++) P[0][i] = 0.0;
    for (i = 0; i < n; i++) P[0][i * n + i] = 1.0;
    matmul(n, A, A, P[1]);
    matmul(n, P[1], P[1], P[2]);
    matmul(n, P[2], P[1], P[3]);
    if (m <= 9) {
        int k;
        matmul(n, P[3], P[1], P[4]); /* A^8 */
        for (i = 0; i < nn; i++) {
            double u = 0.0, v = 0.0;
            for (k = 0; 2 * k <= m - 1; k++) {
                u += b[which][2 * k + 1] * P[k][i];
                v += b[which][2 * k] * P[k][i];
            }
            W[i] = u;
            V[i] = v;
        }
        matmul(n, A, W, U);
    } else {
        const double *c = b[4];
        for (i = 0; i < nn; i++) T[i] = c[13] * P[3][i] + c[11] * P[2][i] + c[9] * P[1][i];
        matmul(n, P[3], T, W);
        for (i = 0; i < nn; i++)
            W[i] = W[i] + c[7] * P[3][i] + c[5] * P[2][i] + c[3] * P[1][i] + c[1] * P[0][i];
        matmul(n, A, W, U);
        for (i = 0; i < nn; i++) T[i] = c[12] * P[3][i] + c[10] * P[2][i] + c[8] * P[1][i];
        matmul(n, P[3], T, V);
        for (i = 0; i < nn; i++)
            V[i] = V[i] + c[6] * P[3][i] + c[4] * P[2][i] + c[2] * P[1][i] + c[0] * P[0][i];
    }
    for (i = 0; i < nn; i++) {
        double u = U[i], v = V[i];
        W[i] = v - u; /* (V - U) E = (V + U) */
        E[i] = v + u;
    }
    solve(n, W, E);
    for (j = 0; j < s; j++) {
        matmul(n, E, E, T);
        for (i = 0; i < nn; i++) E[i] = T[i];
    }
}
