/* The numerics the native models share: the C twin of the taylor_npc core.
 *
 * Every function mirrors one of src/taylor_npc/control/ or peers/ (named beside it) operation for
 * operation, so that a native FMU reproduces its Python twin to rounding: the same
 * evaluation order, pow() where the core writes `**`, the same step-size rules. */
#ifndef NPC_CORE_H
#define NPC_CORE_H

#include "npc_status.h"

/* ------------------------------------------------ arm model (arm_model.py) */

/* ArmParameters: Table 1, the mismatch terms and friction (errata 4 and 5). */
typedef struct {
    double m1, m2, l1, l2, lc1, lc2, I1, I2, g;
    double delta_m2, delta_l2, delta_I2, f_v, f_c, coulomb_width;
} npc_arm_parameters;

/* ArmModel: M11 = k1 + 2 k2 cos q2, M12 = k3 + k2 cos q2, M22 = k3; gravity g1, g2. */
typedef struct {
    double k1, k2, k3, g1, g2, f_v, f_c, width;
} npc_arm_model;

int npc_arm_check(npc_instance *c, const npc_arm_parameters *p);
void npc_arm_model_init(npc_arm_model *m, const npc_arm_parameters *p);
void npc_arm_terms(const npc_arm_model *m, const double x[4], double *M11, double *M12,
                   double *M22, double *b1, double *b2);
int npc_arm_rhs(npc_instance *c, const npc_arm_model *m, const double x[4],
                const double tau[2], double dx[4]);

/* ------------------------------------------------------ gains (gains.py) */

/* alpha_0..alpha_3 of (11) (Q0 NULL) or (23), row-major 2x2 each: alpha[k][0..3]. */
void npc_arm_alphas(double h, const double Q1[2], const double Q2[2], const double *Q0,
                    int printed, int ping, double alpha[4][4]);
/* K, Gamma, V_1 of law (7) for relative degrees (1, 1, 1) and Q = diag(Q): 3x3 each. */
void npc_unicycle_gains(double h, const double Q[3], double K[9], double Gamma[9],
                        double V1[9]);

/* -------------------------------------------------- observer (observer.py) */

typedef struct {
    double L1, L2; /* S^-1 C^T of (34): [2 theta, theta^2] */
    int substeps;  /* RK4 sub-steps over Ts: observer_substeps, or theta dt <= 0.25 */
    int cubic;     /* y between samples: the cubic through the last four measurements
                      (1) or the line through the last two (0) */
    npc_arm_model model;
} npc_observer;

#define NPC_MAX_OBSERVER_SUBSTEPS 100000
/* GauthierObserver(model, theta): gains, automatic sub-steps, linear interpolation. */
int npc_observer_init(npc_instance *c, npc_observer *o, double theta, double Ts,
                      const npc_arm_parameters *nominal);
/* GauthierObserver(substeps=, interpolation=): substeps 0 keeps the automatic count. */
int npc_observer_options(npc_instance *c, npc_observer *o, double substeps, int cubic);
/* measurement_polynomial: per joint y(u) = p0 + p1 u + p2 u^2 + p3 u^3 over the last
 * period, u = 0 at y_hist[n - 2] and 1 at y_hist[n - 1] (oldest first, n >= 2). */
void npc_observer_polynomial(const double y_hist[][2], int n, int cubic, double p[2][4]);
int npc_observer_advance(npc_instance *c, const npc_observer *o, const double x_hat[4],
                         const double p[2][4], const double tau[2], double dt,
                         double x_out[4]);

/* -------------------------------- sampled arm controller (controllers.py) */

#define NPC_Y_HISTORY 3 /* past measurements the cubic needs besides the current one */
typedef struct {
    double x_hat[4], e0[2], e[4], tau_prev[2];
    double y_hist[NPC_Y_HISTORY][2]; /* past measurements, oldest first */
    int n_hist;                      /* how many of them (0: no measurement yet) */
} npc_arm_sampler;

void npc_arm_sampler_reset(npc_arm_sampler *s, int observer, const double x_hat0[4]);
/* ArmController.estimate: the state the law uses at this sample. */
int npc_arm_estimate(npc_instance *c, const npc_arm_sampler *s, const npc_observer *o,
                     int observer, double Ts, const double y[4], double x[4]);
/* ArmController.advance: commit the sample. */
void npc_arm_commit(npc_arm_sampler *s, int observer, int integral, double Ts,
                    const double y[4], const double tau[2], const double x[4],
                    const double e[4]);
int npc_check_tau(npc_instance *c, const char *name, double u1, double u2);

/* ----------------------------------------------- saturation (limits.py) */

/* u_max per input; 0 in an FMU parameter means no limit (INFINITY here). */
typedef struct {
    double u_max[2];
    int active;
} npc_saturation;

int npc_saturation_init(npc_instance *c, npc_saturation *s, const char *name1,
                        double v1, const char *name2, double v2);
void npc_saturate(const npc_saturation *s, double u[2]);

/* ------------------------------------- sampling (npc_fmu_adapter.SampledSlave) */

#define NPC_SAMPLE_TOLERANCE 1e-6
int npc_at_sample(double time, double start_time, long k_next, double Ts);
double npc_sample_end(double t, double dt, double Ts);

/* ---------------------------------------- Dormand-Prince (integrators.py) */

#define NPC_MAX_STATES 4
typedef int (*npc_rhs)(npc_instance *c, const void *context, const double *x, double *dx);

int npc_dopri5_interval(npc_instance *c, npc_rhs fun, const void *context, int n, double t0,
                        const double *y0, double t1, double rtol, double atol, double h_try,
                        double *y1, double *h_next, long *n_steps);

/* ------------------------------------------------ matrix exponential */

/* expm(A) of an n x n row-major matrix, n <= 8: scaling and squaring with the [13/13]
 * Pade approximant (Higham 2005), as taylor_npc.control.matrix_exp.expm. */
void npc_expm(int n, const double *A, double *E);

#endif /* NPC_CORE_H */
