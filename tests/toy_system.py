"""A tiny pure-numpy stand-in system for the study machinery's tests.

First-order plant x' = -k (x - r) from x(0) = x0 with a constant reference r, sampled
every Ts: x(t) = r + (x0 - r) exp(-k t) exactly. The "control" is u = k (r - x).
Parameters that make it misbehave on purpose: ``fail`` (raise RunFailure with partial
signals), ``blowup`` (a NaN in the signals), ``crash`` (the worker process exits),
``sleep`` (seconds of wall time, for the kill tests), ``noise`` (seeded measurement
noise, so the seed matters), ``hang`` (never returns: for the per-run time limit).

The fault tests hold runs in flight without depending on wall time: with the
environment variable ``TOY_GATE`` set to a path, every run first writes
``TOY_GATE.started.<pid>`` and then waits until the file ``TOY_GATE`` exists. The
variable is not a parameter, so a gated run has the same id as an ungated one.

With ``TOY_WRITE_FAULT`` set to ``TRIAL:raise`` or ``TRIAL:exit``, the process that runs
the toy writes the run file of optimisation trial TRIAL by raising, or by exiting
(after the run's outcome was announced early); the runner's own writes are unchanged.
Read where the run executes, so forked and spawned workers both see it.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np

from taylor_npc.studies.backends import Group
from taylor_npc.common.records import RunFailure, RunResult


class ToySystem:
    def __init__(self, t_final: float = 1.0, with_fmu: str | None = None) -> None:
        self.t_final = t_final
        self.with_fmu = with_fmu

    def identity(self):
        return {"backend": "python", "system": "toy", "t_final": self.t_final}

    def parameters(self):
        return {"k": 2.0, "r": 1.0, "x0": 0.0, "Ts": 0.01, "fail": 0.0, "blowup": 0.0,
                "crash": 0.0, "sleep": 0.0, "hang": 0.0, "noise": 0.0, "gain_a": 1.0, "gain_b": 1.0}

    def groups(self):
        return {"gains": Group(("gain_a", "gain_b"), {"low": (0.5, 0.25), "high": (2.0, 4.0)})}

    def signal_names(self):
        return ["plant.x", "reference.r", "controller.u", "e_abs"]

    def fmus(self):
        return {"toy": Path(self.with_fmu)} if self.with_fmu else {}

    def run(self, parameters, seed):
        p = {**self.parameters(), **parameters}
        if os.environ.get("TOY_WRITE_FAULT"):
            _fail_writing(*os.environ["TOY_WRITE_FAULT"].split(":"))
        gate = os.environ.get("TOY_GATE")
        if gate:
            Path(f"{gate}.started.{os.getpid()}").write_text("")
            while not Path(gate).exists():
                time.sleep(0.01)
        if p["hang"]:
            threading.Event().wait()
        if p["sleep"]:
            time.sleep(p["sleep"])
        if p["crash"]:
            os._exit(3)
        t = np.arange(int(round(self.t_final / p["Ts"])) + 1) * p["Ts"]
        x = p["r"] + (p["x0"] - p["r"]) * np.exp(-p["k"] * t)
        if p["noise"]:
            x = x + p["noise"] * np.random.default_rng(seed).standard_normal(t.size)
        # An environment variable the system reads, for the test that workers see the
        # runner's environment as it is when a study starts.
        r = np.full_like(t, p["r"] + float(os.environ.get("TOY_REFERENCE_OFFSET", "0")))
        u = p["k"] * (r - x) * p["gain_a"] * p["gain_b"]
        sig = {"plant.x": x, "reference.r": r, "controller.u": u, "e_abs": np.abs(x - r)}
        if p["blowup"]:
            sig["plant.x"] = sig["plant.x"].copy()
            sig["plant.x"][t.size // 2:] = np.nan
        if p["fail"]:
            n = t.size // 4
            raise RunFailure("toy failure on purpose",
                             RunResult(t[:n], {k: v[:n] for k, v in sig.items()}))
        return RunResult(t, sig, {"toy": True})


def _fail_writing(trial: str, how: str) -> None:
    """archive.write_run of this process failing for ``trial``'s run file."""
    import json

    from taylor_npc.archive import runs as archive

    write = archive.write_run
    if getattr(write, "toy_fault", False):
        return

    def writing(path, result, records, attachments):
        if json.loads(records["run"]["labels"]).get("trial") == int(trial):
            if how == "exit":
                os._exit(3)
            raise RuntimeError("the writer failed on purpose")
        return write(path, result, records, attachments)

    writing.toy_fault = True
    archive.write_run = writing


def make(t_final: float = 1.0, with_fmu: str | None = None) -> ToySystem:
    return ToySystem(t_final, with_fmu)
