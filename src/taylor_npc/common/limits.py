"""Default limits on the work one command may ask for, checked at validation.

Each limit refuses a study or system file before anything is allocated or run, with
one line giving the count and the limit. They are far above any study the project
ships and far below what exhausts a shared machine; where a user may legitimately need
more, a study key (``limits:``) or a command-line flag raises them. The limits of the
YAML reader itself (size, nesting, alias expansion) are in
:mod:`taylor_npc.common.yaml_marks`.
"""

from __future__ import annotations

import math
from typing import Mapping

__all__ = ["MAX_RUNS", "MAX_SAMPLES", "RUN_TIMEOUT_S", "MAX_SUBSTEPS", "controller_work"]

#: Runs of one study's design (``limits.runs`` in a study file, ``--max-runs``).
MAX_RUNS = 100_000

#: Samples of one run, (stop - start) / step: 10^7 samples of a few signals are
#: several hundred MB in memory (``limits.samples`` in a study file, ``--max-samples``).
MAX_SAMPLES = 10_000_000

#: Wall-clock seconds one run of a study may take before its worker is killed and the
#: run recorded failed (``executor.run_timeout``, ``--run-timeout``; 0 for no limit).
RUN_TIMEOUT_S = 3600.0


# --- the cost of a run, known before it runs ---------------------------------------------

#: Controller samples times observer RK4 sub-steps of one run, summed over its sampled
#: controllers (``limits.substeps`` in a study file, ``--max-substeps``). A sub-step of
#: the Python observer costs 10 to 50 us, so 10^8 of them is about what finishes within
#: the default run time limit on a quiet machine; the shipped studies need at most 10^5.
MAX_SUBSTEPS = 100_000_000


def controller_work(values: Mapping[str, float], start: float, stop: float,
                    limit: int = MAX_SUBSTEPS) -> list[tuple[str, str]]:
    """The sampled controllers of a run whose cost exceeds ``limit``, and why.

    A component with a sample period ``C.Ts`` computes ``(stop - start) / Ts`` samples;
    with a Gauthier observer (``C.theta``; ``C.observer`` unset or true) each sample is
    :func:`~taylor_npc.control.observer.substeps_needed` RK4 sub-steps of (33), the
    automatic count growing with ``theta Ts`` (``C.observer_substeps`` 0) or fixed by
    it. Neither a huge ``theta``, a huge ``observer_substeps`` nor a tiny ``Ts`` makes
    the master take more communication steps, so the samples limit does not see them.

    Parameters
    ----------
    values : mapping
        Every parameter of the run, ``component.variable`` (defaults included).
    start, stop : float
        The run's time span, s.
    limit : int
        Largest sum of samples times sub-steps allowed.

    Returns
    -------
    list of (str, str)
        ``(parameter, message)`` for each component over the limit: the parameter that
        makes it so (``observer_substeps``, ``theta`` or ``Ts``) and one line with the
        count and the limit.
    """
    from ..control.observer import substeps_needed

    out = []
    for key in sorted(values):
        comp, _, var = key.rpartition(".")
        if var != "Ts" or not comp:
            continue
        Ts = float(values[key])
        if not Ts > 0:
            continue  # refused by the component itself
        samples = (stop - start) / Ts
        theta = values.get(f"{comp}.theta")
        fixed = float(values.get(f"{comp}.observer_substeps", 0) or 0)
        observer = theta is not None and bool(values.get(f"{comp}.observer", 1))
        n = substeps_needed(float(theta), Ts, fixed) if observer and theta > 0 else 1.0
        work = samples * n
        if not work > limit:
            continue
        total = f"{work:.6g}" if math.isfinite(work) else "unboundedly many"
        if observer and fixed > 0 and n > 1:
            blame = f"{comp}.observer_substeps"
            why = (f"{blame} = {n:.6g} sub-steps per sample: {total} over the "
                   f"{samples:.6g} samples of the run")
        elif observer and n > 1:
            blame = f"{comp}.theta"
            why = (f"{blame} = {float(theta):.6g} 1/s with Ts = {Ts:g} s needs {n:.6g} observer "
                   f"sub-steps per sample: {total} over the {samples:.6g} samples of the run")
        else:
            blame = key
            why = f"{blame} = {Ts:g} s: {total} controller samples over the {stop - start:g} s run"
        out.append((blame, f"{why}; the limit is {limit} sub-steps (raise it with "
                           "limits.substeps or --max-substeps)"))
    return out
