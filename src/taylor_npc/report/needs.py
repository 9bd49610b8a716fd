"""The paper's settings (Section 3) as run selections: what each figure of the report
takes from the archive (:data:`PAPER_RUNS`), and the parameter sets the claims table
builds its selections from (:mod:`taylor_npc.report.claims`).

Every selection names its stop time, the observer's options and the implementation
(``system.fmus``: 0, the Python one), besides the paper's values: a run that differs in
any of them is another run (:mod:`taylor_npc.report.select`).
"""

from __future__ import annotations

from .select import TWINS_KEY, Need

__all__ = ["NOMINAL", "MISMATCH", "COULOMB", "ARM", "SAMPLED", "OBSERVER", "MEASURED", "TIGHT",
           "PRINTED", "INTEGRAL", "UNICYCLE", "PYTHON", "STOP_NOMINAL", "STOP_MISMATCH",
           "PAPER_RUNS"]

_D = "plant.delta_"
NOMINAL = {f"{_D}m2": 0.0, f"{_D}l2": 0.0, f"{_D}I2": 0.0, "plant.f_v": 0.0, "plant.f_c": 0.0}
#: Section 3.2: payload on link 2 and friction (the group level "mismatch: paper").
MISMATCH = {f"{_D}m2": 5.0, f"{_D}l2": 0.3, f"{_D}I2": 1.0 / 6.0, "plant.f_v": 10.0,
            "plant.f_c": 10.0}
#: The project's reading of the paper's friction (erratum 4, docs/derivation.md section 4).
COULOMB = {"plant.coulomb_width": 0.01}
ARM = {"controller.h": 0.01, "controller.Q1_11": 200.0, "controller.Q1_22": 200.0,
       "controller.Q2_11": 200.0, "controller.Q2_22": 200.0}
#: The sample period (not in the paper; docs/derivation.md section 10).
SAMPLED = {"controller.Ts": 0.001}
#: Gauthier's observer as the project runs it: theta = 50 1/s (not given in the paper,
#: erratum 3), one RK4 step per sample, the line through the last two measurements.
OBSERVER = {"controller.observer": 1.0, "controller.observer_substeps": 0.0,
            "controller.observer_cubic": 0.0, "controller.theta": 50.0}
#: Measured velocities instead of the observer.
MEASURED = {"controller.observer": 0.0}
TIGHT = {"controller.R_11": 1e-12, "controller.R_22": 1e-12}
PRINTED = {"controller.R_11": 1e-8, "controller.R_22": 1e-8}
INTEGRAL = {"controller.integral": 1.0, "controller.Q0_11": 1e4, "controller.Q0_22": 1e4}
UNICYCLE = {"controller.h": 0.01, "controller.Q_11": 1e4, "controller.Q_22": 1e4,
            "controller.Q_33": 1e4, "controller.R_11": 1e-7, "controller.R_22": 1e-7,
            "plant.d": 0.5, "reference.v_ref": 15.0, "reference.w_ref": 4.0}
#: The Python implementation (the Python FMUs, or the core backend itself).
PYTHON = {TWINS_KEY: 0.0}
#: Stop times of the paper's figures: the unicycle (Figs. 1-3) and the arm's nominal
#: motion (Figs. 4-7) over 3 s; Fig. 8 over 20 s, as README shows it (the integral
#: action's slow decay, docs/derivation.md section 7, is the claims table's 60 s row).
STOP_NOMINAL, STOP_MISMATCH = 3.0, 20.0


def _arm(*parts: dict, stop: float, label: str) -> Need:
    values: dict[str, float] = {}
    for part in (ARM, SAMPLED, PYTHON) + parts:
        values.update(part)
    return Need({**values, "experiment.stop": stop}, label=label)


#: The runs each figure needs, by their full identity (parameter values, stop time
#: included, under the systems' ``component.variable`` names; archives with the older
#: flat names are translated): label -> alternatives; the first one that any run meets
#: is used, and exactly one run must meet it.
PAPER_RUNS: dict[str, list[Need]] = {
    # The literal reading of (29) (the paper's printed one); archives from before the
    # option (issue 16) have no reference.offset_reading.
    "unicycle": [Need({**UNICYCLE, **PYTHON, "reference.offset_reading": 0.0,
                       "experiment.stop": STOP_NOMINAL}, label="unicycle"),
                 Need({**UNICYCLE, **PYTHON, "experiment.stop": STOP_NOMINAL},
                      label="unicycle")],
    "arm tight": [_arm(OBSERVER, NOMINAL, TIGHT, {"controller.integral": 0.0},
                       stop=STOP_NOMINAL, label="arm tight")],
    "arm printed": [_arm(OBSERVER, NOMINAL, PRINTED, {"controller.integral": 0.0},
                         stop=STOP_NOMINAL, label="arm printed")],
    "mismatch": [_arm(OBSERVER, MISMATCH, COULOMB, R, {"controller.integral": 0.0},
                      stop=STOP_MISMATCH, label="mismatch") for R in (TIGHT, PRINTED)],
    "integral exact": [_arm(OBSERVER, MISMATCH, COULOMB, R, INTEGRAL,
                            {"controller.printed_alpha": 0.0}, stop=STOP_MISMATCH,
                            label="integral exact") for R in (TIGHT, PRINTED)],
    "integral printed": [_arm(OBSERVER, MISMATCH, COULOMB, R, INTEGRAL,
                              {"controller.printed_alpha": 1.0}, stop=STOP_MISMATCH,
                              label="integral printed") for R in (TIGHT, PRINTED)],
}
