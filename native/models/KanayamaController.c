/* KanayamaController: Kanayama's tracking law for the unicycle, the peer of law (30).
 *
 *     p_e = [x_e, y_e, theta_e] = T(theta) (Z_ref - Z)          (Kanayama 1990, (3))
 *     v = v_ref cos(theta_e) + Kx x_e
 *     w = w_ref + v_ref (Ky y_e + Ktheta sin(theta_e))          (Kanayama 1990, (5))
 *
 * with v_ref, w_ref read from the reference's velocity and the axle centre
 * reconstructed d ahead: taylor_npc.peers.kanayama and fmu_src/KanayamaController.py. */
#include <math.h>

#include "npc_fmu.h"

int model_configure(npc_instance *c) {
    ModelState *s = STATE(c);
    if (npc_require_positive(c, "Kx", R(c, Kx)) || npc_require_positive(c, "Ky", R(c, Ky)) ||
        npc_require_positive(c, "Ktheta", R(c, Ktheta)) ||
        npc_require_nonnegative(c, "d", R(c, d)))
        return 1;
    if (npc_saturation_init(c, &s->saturation, "v_max", R(c, v_max), "w_max", R(c, w_max)))
        return 1;
    return npc_require_positive(c, "Ts", R(c, Ts));
}

/* KanayamaLaw.control */
static int control(npc_instance *c, const ModelState *s, const double Z[3],
                   const double Zr[3], const double Zrd[3], double U[2]) {
    double co = cos(Z[2]), si = sin(Z[2]), d = R(c, d);
    double x = Z[0] - d * co, y = Z[1] - d * si; /* axle centre (d = 0: Z itself) */
    double dx = Zr[0] - x, dy = Zr[1] - y;
    double x_e = co * dx + si * dy; /* Kanayama (3): p_e = T(theta) (p_ref - p) */
    double y_e = -si * dx + co * dy;
    double th_e = Zr[2] - Z[2];
    double cr = cos(Zr[2]), sr = sin(Zr[2]);
    double v_ref = cr * Zrd[0] + sr * Zrd[1];
    double w_ref = Zrd[2];
    U[0] = v_ref * cos(th_e) + R(c, Kx) * x_e; /* Kanayama (5) */
    U[1] = w_ref + v_ref * (R(c, Ky) * y_e + R(c, Ktheta) * sin(th_e));
    if (npc_check_tau(c, "U", U[0], U[1])) return 1;
    npc_saturate(&s->saturation, U);
    return 0;
}

#include "unicycle_sampled.h" /* sampling, zero-order hold */
