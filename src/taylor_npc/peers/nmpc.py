"""On-line NMPC of the two-link arm with CasADi: the peer that optimises at every sample.

Needs the optional extra: ``pip install taylor-npc[peers]``.  Importing this module
imports casadi.

The problem solved at each sample is cost (10) itself, without the Taylor
approximation of the prediction:

    min_u  1/2 int_0^h (e1^T Q1 e1 + T^2 e2^T Q2 e2) dT + 1/2 mean_k u_k^T R u_k
    s.t.   x' = f(x) + g(x) u  (the nominal arm (31)),  x(0) = x_hat,
           |u_i| <= tau_max_i.

How it matches law (11)
-----------------------
* Same horizon ``h`` and weights ``Q1``, ``Q2``, ``R``; the velocity weight carries the
  paper's ``T^2``.  With one control move (``moves = 1``, the default) the input is held
  constant over the horizon, as in the paper's derivation, and the R term equals
  ``1/2 u^T R u`` of (10); with ``moves = N`` every interval has its own input and the R
  term is their mean (equal to (10) when all are equal).
* The reference over the horizon is extrapolated from the same inputs the law takes,
  ``q_ref + T q_dot_ref + T^2/2 q_ddot_ref`` (the paper's prediction of the reference),
  so NMPC needs no other signal than ArmController.fmu gets.
* Differences from law (11): the exact nonlinear prediction (RK4) instead of the
  second-order Taylor expansion, and torque limits as constraints instead of clipping.

Transcription: multiple shooting on ``N`` intervals of ``h / N`` (one RK4 step of
the nominal arm each, by default), Simpson's rule for the cost integral on the
shooting nodes (``N`` even).  The cost is divided by ``h^5/20 ||Q1 + 4 Q2||`` (the
scale of alpha_3 in (11)), which leaves the minimiser unchanged and keeps the
Hessian near unity for the solvers' tolerances.

Solvers
-------
``ipopt``
    Interior point, solved to convergence at each sample, warm-started from the last
    solution.
``sqp``
    Real-time iteration with CasADi's own SQP: ``sqpmethod`` with one iteration per
    sample (``max_iter = 1``), exact Hessian, QP by qpOASES, warm-started from the last
    solution (primal and dual); the first sample iterates to convergence.
``rti``
    Hand-rolled real-time iteration (Diehl et al., 2005): the objective is a convex
    quadratic, so its Hessian is the constant Gauss-Newton one, computed once; each
    sample linearises the shooting constraints at the last solution (one CasADi
    function call), solves that QP with qpOASES and takes the full step. The first
    sample iterates to convergence.

qpOASES hot-starts each QP from its previous working set (state inside the QP
solver, not the controller's): two evaluations of the same sample agree to rounding
(measured: 1 ulp), not bitwise. IPOPT's answers are bitwise repeatable.

References
----------
Andersson, J. A. E. et al. (2019), CasADi: a software framework for nonlinear
optimization and optimal control, Math. Prog. Comp. 11, 1-36.
Diehl, M., Bock, H. G. and Schloeder, J. P. (2005), A real-time iteration scheme for
nonlinear optimization in optimal feedback control, SIAM J. Control Optim. 43(5).
Bock, H. G. and Plitt, K. J. (1984), A multiple shooting algorithm for direct
solution of optimal control problems, IFAC World Congress.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from typing import Iterator, Sequence

import casadi as ca
import numpy as np

from ..control.arm_model import ArmModel, ArmParameters
from ..control.controllers import ArmController, tracking_error
from ..control.errors import ParameterError, as_weight, require_finite, require_positive
from ..control.observer import GauthierObserver

__all__ = ["SOLVERS", "arm_rhs_casadi", "ArmNmpc", "NmpcController"]

SOLVERS = ("ipopt", "sqp", "rti")


def arm_rhs_casadi(model: ArmModel, x: ca.SX, u: ca.SX) -> ca.SX:
    """Eq. (31) of the nominal arm in CasADi symbols.

    The same unrolled terms as :meth:`taylor_npc.control.arm_model.ArmModel.terms` (the
    constants k1, k2, k3, g1, g2 are the model's own); a test checks both agree.
    """
    q1, q2, qd1, qd2 = x[0], x[1], x[2], x[3]
    c2 = ca.cos(q2)
    hs = model.k2 * ca.sin(q2)
    c12 = ca.cos(q1 + q2)
    M11 = model.k1 + 2.0 * model.k2 * c2
    M12 = model.k3 + model.k2 * c2
    M22 = model.k3
    b1 = -hs * (2.0 * qd1 * qd2 + qd2 * qd2) + model.g1 * ca.cos(q1) + model.g2 * c12
    b2 = hs * qd1 * qd1 + model.g2 * c12
    det = M11 * M22 - M12 * M12
    r1, r2 = u[0] - b1, u[1] - b2
    return ca.vertcat(qd1, qd2, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det)


@contextlib.contextmanager
def _without_stdout() -> Iterator[None]:
    """Silence file descriptor 1 while qpOASES objects are created.

    qpOASES prints its copyright banner from the constructor, before CasADi applies
    ``printLevel: none``; every NMPC built would print it. Only stdout, only during
    construction: errors still raise, and stderr is untouched.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class ArmNmpc:
    """Multiple-shooting NMPC for the arm; see the module docstring.

    Parameters
    ----------
    model : ArmParameters
        The model the controller knows (its nominal part is used).
    h : float
        Prediction horizon, s (as law (11)).
    Q1, Q2, R : float, (2,) or (2, 2)
        Weights of cost (10).
    N : int
        Shooting intervals over the horizon (even: Simpson's rule).
    moves : int
        Control moves over the horizon, 1 <= moves <= N; interval k uses move
        ``k * moves // N``.
    solver : {'ipopt', 'sqp'}
    tau_max : (2,) sequence or None
        Torque limits, N m, as bound constraints.
    rk4_steps : int
        RK4 steps per shooting interval.
    """

    def __init__(self, model: ArmParameters, h: float, Q1, Q2, R, N: int = 10, moves: int = 1,
                 solver: str = "ipopt", tau_max: Sequence[float | None] | None = None,
                 rk4_steps: int = 1):
        self.h = require_positive("h", h)
        self.Q1 = as_weight("Q1", Q1, 2, definite=True)
        self.Q2 = as_weight("Q2", Q2, 2, definite=True)
        self.R = as_weight("R", R, 2, definite=False)
        if not (isinstance(N, int) and N >= 2 and N % 2 == 0):
            raise ParameterError(f"N must be an even integer >= 2, got {N!r}")
        if not (isinstance(moves, int) and 1 <= moves <= N):
            raise ParameterError(f"moves must be an integer in [1, N = {N}], got {moves!r}")
        if solver not in SOLVERS:
            raise ParameterError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if not (isinstance(rk4_steps, int) and rk4_steps >= 1):
            raise ParameterError(f"rk4_steps must be an integer >= 1, got {rk4_steps!r}")
        self.N, self.moves, self.solver_name, self.rk4_steps = N, moves, solver, rk4_steps
        lim = [math.inf] * 2 if tau_max is None else [math.inf if v is None else float(v) for v in tau_max]
        if len(lim) != 2 or not all(v > 0.0 for v in lim):
            raise ParameterError(f"tau_max must be two limits > 0 (or None), got {tau_max!r}")
        self.tau_max = lim
        self.model = ArmModel(model.nominal())
        self._build()
        self.integral = False  # no integral action (the convention of ArmLaw)

    # --------------------------------------------------------------- transcription
    def _build(self) -> None:
        N, m, h = self.N, self.moves, self.h
        dt = h / N
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u", 2)
        f = ca.Function("f", [x, u], [arm_rhs_casadi(self.model, x, u)])
        xk, hs = x, dt / self.rk4_steps
        for _ in range(self.rk4_steps):
            k1 = f(xk, u)
            k2 = f(xk + hs / 2 * k1, u)
            k3 = f(xk + hs / 2 * k2, u)
            k4 = f(xk + hs * k3, u)
            xk = xk + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.Function("F", [x, u], [xk])

        X = [ca.MX.sym(f"X{k}", 4) for k in range(N + 1)]
        U = [ca.MX.sym(f"U{j}", 2) for j in range(m)]
        p = ca.MX.sym("p", 10)  # x(0), q_ref, q_dot_ref, q_ddot_ref
        x0, qr, qdr, qddr = p[0:4], p[4:6], p[6:8], p[8:10]
        Q1, Q2, R = (ca.DM(W) for W in (self.Q1, self.Q2, self.R))
        simpson = [1.0] + [4.0 if k % 2 else 2.0 for k in range(1, N)] + [1.0]
        J = 0
        for k in range(N + 1):
            T = k * dt
            e1 = X[k][0:2] - (qr + T * qdr + T * T / 2 * qddr)
            e2 = X[k][2:4] - (qdr + T * qddr)
            J += dt / 3 * simpson[k] * 0.5 * (ca.bilin(Q1, e1, e1) + T * T * ca.bilin(Q2, e2, e2))
        g = [X[0] - x0]
        for k in range(N):
            uk = U[k * m // N]
            J += 0.5 / N * ca.bilin(R, uk, uk)
            g.append(X[k + 1] - F(X[k], uk))
        scale = h**5 / 20 * np.linalg.norm(self.Q1 + 4 * self.Q2, 2)  # alpha_3 of (11)
        nlp = {"x": ca.vertcat(*X, *U), "p": p, "f": J / scale, "g": ca.vertcat(*g)}
        self._F = F
        self._J = ca.Function("J", [nlp["x"], p], [J])
        self.n_w = 4 * (N + 1) + 2 * m
        self.n_g = 4 * (N + 1)
        lbw = [-math.inf] * (4 * (N + 1)) + [-v for v in self.tau_max] * m
        self._lbw, self._ubw = lbw, [-v for v in lbw]
        if self.solver_name == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                    "ipopt.tol": 1e-8, "ipopt.warm_start_init_point": "yes",
                    "error_on_fail": False, "expand": True}
            self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
            self._cold = self._solver
        elif self.solver_name == "rti":
            w, pp = nlp["x"], nlp["p"]
            H = ca.hessian(nlp["f"], w)[0]
            Hf = ca.Function("H", [w, pp], [H])
            self._H = Hf(np.zeros(self.n_w), np.zeros(10))  # constant: the cost is quadratic
            if ca.depends_on(H, ca.vertcat(w, pp)):
                raise RuntimeError("the cost Hessian must be constant")
            self._lin = ca.Function("lin", [w, pp], [ca.gradient(nlp["f"], w), nlp["g"],
                                                     ca.jacobian(nlp["g"], w)]).expand()
            A_sp = ca.jacobian(nlp["g"], w).sparsity()
            with _without_stdout():
                self._qp = ca.conic("rti_qp", "qpoases", {"h": self._H.sparsity(), "a": A_sp},
                                    {"printLevel": "none", "error_on_fail": False})
            self._lbw_np, self._ubw_np = np.array(lbw), -np.array(lbw)
            self._solver = self._cold = None
        else:
            base = {"qpsol": "qpoases", "print_header": False, "print_iteration": False,
                    "print_time": False, "print_status": False, "error_on_fail": False, "expand": True,
                    "qpsol_options": {"printLevel": "none", "error_on_fail": False}}
            with _without_stdout():
                self._solver = ca.nlpsol("nmpc_rti", "sqpmethod", nlp, {**base, "max_iter": 1})
                self._cold = ca.nlpsol("nmpc_sqp", "sqpmethod", nlp, {**base, "max_iter": 50})

    # ---------------------------------------------------------------------- solve
    def solve(self, x: Sequence[float], q_ref: Sequence[float], qd_ref: Sequence[float],
              qdd_ref: Sequence[float], warm: tuple | None = None) -> tuple[list[float], tuple, bool]:
        """One sample: ``(tau, warm_next, success)``.

        ``warm`` is the ``warm_next`` of the previous sample (primal and dual values),
        or None for a cold start (IPOPT from rest; SQP iterated to convergence).
        """
        p = [*x, *q_ref, *qd_ref, *qdd_ref]
        if self.solver_name == "rti":
            return self._rti(p, warm)
        if warm is None:
            w0 = list(x) * (self.N + 1) + [0.0, 0.0] * self.moves
            args = {"x0": w0}
            solver = self._cold
        else:
            w0, lam_x, lam_g = warm
            args = {"x0": w0, "lam_x0": lam_x, "lam_g0": lam_g}
            solver = self._solver
        sol = solver(p=p, lbx=self._lbw, ubx=self._ubw, lbg=0.0, ubg=0.0, **args)
        stats = solver.stats()
        # one SQP iteration by design ends at the iteration limit; anything else failed
        ok = bool(stats["success"]) or (solver is not self._cold
                                        and stats["return_status"] == "Maximum_Iterations_Exceeded")
        w = sol["x"].full().ravel()
        tau = w[4 * (self.N + 1): 4 * (self.N + 1) + 2].tolist()
        require_finite("tau", tau)
        warm_next = (w.tolist(), sol["lam_x"].full().ravel().tolist(),
                     sol["lam_g"].full().ravel().tolist())
        return [min(max(t, -lim), lim) for t, lim in zip(tau, self.tau_max)], warm_next, ok

    def cost(self, x: Sequence[float], q_ref: Sequence[float], qd_ref: Sequence[float],
             qdd_ref: Sequence[float], tau: Sequence[float]) -> float:
        """Cost (10) as transcribed here of holding ``tau`` over the whole horizon."""
        X = [np.asarray(x, dtype=float)]
        for _ in range(self.N):
            X.append(self._F(X[-1], tau).full().ravel())
        w = np.concatenate([*X, np.tile(np.asarray(tau, dtype=float), self.moves)])
        return float(self._J(w, [*x, *q_ref, *qd_ref, *qdd_ref]))

    def _rti(self, p: list, warm: tuple | None):
        """Gauss-Newton real-time iteration: one QP at the last solution, full step."""
        if warm is None:
            w = np.array(p[:4] * (self.N + 1) + [0.0, 0.0] * self.moves)
            iterations, tol = 50, 1e-10
        else:
            w = np.array(warm[0])
            iterations, tol = 1, math.inf
        ok = True
        for _ in range(iterations):
            grad, g, A = self._lin(w, p)
            sol = self._qp(h=self._H, g=grad, a=A, lba=-g, uba=-g,
                           lbx=self._lbw_np - w, ubx=self._ubw_np - w)
            ok = bool(self._qp.stats()["success"])
            dw = sol["x"].full().ravel()
            w = w + dw
            if np.abs(dw).max() <= tol * (1.0 + np.abs(w).max()):
                break
        tau = w[4 * (self.N + 1): 4 * (self.N + 1) + 2].tolist()
        require_finite("tau", tau)
        return [min(max(t, -lim), lim) for t, lim in zip(tau, self.tau_max)], (w.tolist(),), ok


class NmpcController(ArmController):
    """:class:`ArmNmpc` sampled at ``Ts``, with the observer (33) or measured velocities.

    The warm start is discrete-time state: :meth:`evaluate` computes it without
    committing, :meth:`advance` commits it, ``get_state`` / ``set_state`` carry it.
    """

    def __init__(self, nmpc: ArmNmpc, Ts: float, observer: GauthierObserver | None = None):
        self.nmpc = nmpc
        super().__init__(nmpc, Ts, observer)  # type: ignore[arg-type]

    def reset(self) -> None:
        super().reset()
        self.warm: tuple | None = None
        self.n_failed = 0
        self._pending: tuple | None = None

    def evaluate(self, y, q_ref, qd_ref, qdd_ref):
        x = self.estimate(y, q_ref, qd_ref, qdd_ref)
        tau, warm, ok = self.nmpc.solve(x, q_ref, qd_ref, qdd_ref, self.warm)
        self._pending = (tau, warm, ok)
        return tau, x, tracking_error(x, q_ref, qd_ref)

    def advance(self, y, tau, x, e) -> None:
        super().advance(y, tau, x, e)
        if self._pending is not None and self._pending[0] == list(tau):
            self.warm = self._pending[1]
            self.n_failed += not self._pending[2]
        self._pending = None

    def get_state(self) -> tuple:
        return (super().get_state(), self.warm, self.n_failed)

    def set_state(self, state: tuple) -> None:
        base, self.warm, self.n_failed = state
        super().set_state(base)
        self._pending = None
