"""Optimisation studies (design kind ``optimize``): validation, seeded trials that
reproduce, constraints, every trial an ordinary archived run, Dask and the local pool."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from study_helpers import cli, cli_env, write_study
from taylor_npc.archive.runs import read_run
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import StudyError, load_study

METRICS = """\
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
  u_max: {type: max_control, signals: [controller.u]}
"""


def optimize(body: str) -> str:
    """A toy study whose design is ``optimize`` with ``body`` (indented under it)."""
    lines = "\n".join("    " + ln for ln in textwrap.dedent(body).strip().splitlines())
    return f"design:\n  optimize:\n{lines}\n" + METRICS


def errors_of(path) -> list[str]:
    with pytest.raises(StudyError) as exc:
        load_study(path)
    return exc.value.errors


def trials_of(out) -> list[tuple]:
    """(number, state, params, values) of every trial, from the optimisation's index."""
    rec = json.loads((out / "optimization.json").read_text())
    return [(t["number"], t["state"], t["params"], t["values"]) for t in rec["trials"]]


# --- validation ---------------------------------------------------------------------------

K = "parameters: {k: {low: 0.5, high: 5, scale: log}}"


@pytest.mark.parametrize("body, line, text", [
    (f"{K}\nobjectives: {{e_rms: minimize}}\n", 4, "design.optimize: missing required key 'trials'"),
    ("parameters: {k: {low: 5, high: 0.5}}\nobjectives: {e_rms: minimize}\ntrials: 4", 5,
     "design.optimize.parameters.k: empty range: high 0.5 <= low 5"),
    ("parameters: {k: {low: 0, high: 5, scale: log}}\nobjectives: {e_rms: minimize}\ntrials: 4", 5,
     "design.optimize.parameters.k: a log range needs low > 0"),
    ("parameters: {k: {low: 1, high: 5, choices: [1, 2]}}\nobjectives: {e_rms: minimize}\ntrials: 4",
     5, "design.optimize.parameters.k: give 'low' and 'high' (a range, with 'scale', 'type', "
        "'step') or 'choices' (a list)"),
    ("parameters: {kk: {low: 1, high: 5}}\nobjectives: {e_rms: minimize}\ntrials: 4", 5,
     "design.optimize.parameters.kk: unknown parameter 'kk' (a name of its own needs "
     "'sets: [parameter, ...]')"),
    ("parameters: {G: {sets: [gain_a, gain_c], low: 1, high: 5}}\nobjectives: {e_rms: minimize}\n"
     "trials: 4", 5, "design.optimize.parameters.G.sets[1]: unknown parameter 'gain_c'"),
    ("parameters: {gains: {choices: [low, heavy]}}\nobjectives: {e_rms: minimize}\ntrials: 4", 5,
     "design.optimize.parameters.gains.choices[1]: group 'gains' has no level 'heavy' "
     "(levels: high, low)"),
    ("parameters: {G: {sets: [gain_a], low: 1, high: 2}, gains: {choices: [low]}}\n"
     "objectives: {e_rms: minimize}\ntrials: 4", 5,
     "design.optimize.parameters.gains: 'gain_a' is already set by design.optimize.parameters.G"),
    ("parameters: {x0: {low: 0.5, high: 3, type: int}}\nobjectives: {e_rms: minimize}\ntrials: 4",
     5, "design.optimize.parameters.x0.low: an int range takes whole numbers, got 0.5"),
    (f"{K}\nobjectives: {{e_max: minimize}}\ntrials: 4", 6,
     "design.optimize.objectives.e_max: no metric named 'e_max' (metrics: e_rms, u_max)"),
    (f"{K}\nobjectives: {{e_rms: smaller}}\ntrials: 4", 6,
     "design.optimize.objectives.e_rms: expected one of: minimize, maximize; got string 'smaller'"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\nconstraints: ['u_max < 3']\ntrials: 4", 7,
     "design.optimize.constraints[0]: expected 'METRIC <= NUMBER' or 'METRIC >= NUMBER', "
     "got 'u_max < 3'"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\nconstraints: ['tau <= 3']\ntrials: 4", 7,
     "design.optimize.constraints[0]: no metric named 'tau' (metrics: e_rms, u_max)"),
    (f"{K}\nobjectives: {{e_rms: minimize, u_max: minimize}}\nsampler: cmaes\ntrials: 4", 7,
     "design.optimize.sampler: CMA-ES optimises one objective; these are 2 (use nsga2 or tpe)"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\nsampler: bayes\ntrials: 4", 7,
     "design.optimize.sampler: expected one of: tpe, cmaes, nsga2, random; got string 'bayes'"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\nsampler: {{name: tpe, population: 8}}\ntrials: 4", 7,
     "design.optimize.sampler.population: 'population' is for cmaes and nsga2"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 0", 7,
     "design.optimize.trials: must be >= 1, got 0"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 4\nbaselines: {{paper: {{k: 9}}}}", 8,
     "design.optimize.baselines.paper.k: 9 is outside [0.5, 5]"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 4\nbaselines: {{paper: {{r: 1}}}}", 8,
     "design.optimize.baselines.paper: baseline 'paper' gives no value for 'k' (a baseline "
     "is a complete trial)"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 1\nbaselines: {{a: {{k: 1}}, b: {{k: 2}}}}", 7,
     "design.optimize.trials: 1 trials cannot hold the 2 baselines"),
    (f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 4\nbatch: 0", 8,
     "design.optimize.batch: must be >= 1, got 0"),
])
def test_schema_errors_of_the_optimize_kind(tmp_path, body, line, text):
    p = write_study(tmp_path, optimize(body))
    assert f"{p}:{line}: {text}" in errors_of(p)


def test_optimize_is_the_whole_design(tmp_path):
    p = write_study(tmp_path, textwrap.dedent("""\
        design:
          product:
            - grid: {r: [1, 2]}
            - optimize: {parameters: {k: {low: 1, high: 2}}, objectives: {e_rms: minimize}, trials: 2}
        """) + METRICS)
    assert errors_of(p) == [f"{p}:6: design.product[1].optimize: an optimize design is the "
                            "whole design of a study, not a factor of a product"]


def test_trials_count_against_the_run_limit(tmp_path):
    p = write_study(tmp_path, optimize(f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 50"))
    with pytest.raises(StudyError) as exc:
        load_study(p, max_runs=20)
    assert exc.value.errors == [f"{p}:3: design: 50 runs, the limit is 20 (raise it with "
                                "limits.runs or --max-runs)"]


def test_a_range_end_the_system_refuses_is_found_before_any_trial(tmp_path):
    # The ends of each range are checked against the system like any case: a stop time
    # of 1e5 s at 1 ms is 1e8 samples, over the limit of 1e7.
    p = write_study(tmp_path, """\
        design:
          optimize:
            parameters: {experiment.stop: {low: 0.1, high: 1.0e5, scale: log}}
            objectives: {tau_max: minimize}
            trials: 4
        metrics:
          tau_max: {type: max_control, signals: [controller.tau1]}
        """, header="study: s\nsystem: {backend: core, preset: arm-nominal-tight}\n")
    assert errors_of(p) == [f"{p}:4: design: 1e+08 samples per run (stop 100000 s, step "
                            "0.001 s), the limit is 10000000 (raise it with limits.samples "
                            "or --max-samples)"]


@pytest.mark.parametrize("how, text", [
    ("", "warning: TPE draws its first 10 trials at random, so 8 trials are a random search "
         "(lower sampler.startup_trials)"),
    ("sampler: nsga2", "warning: NSGA-II's first generation is 50 random trials, so 8 trials "
                       "never breed (lower sampler.population)"),
])
def test_an_optimisation_its_sampler_cannot_do_is_run_with_a_warning(tmp_path, how, text):
    p = write_study(tmp_path, optimize(f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 8\n{how}"))
    assert load_study(p).warnings == [f"{p}:7: design.optimize.trials: {text}"]
    ok = write_study(tmp_path, optimize(f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 8\n"
                                        "sampler: {name: tpe, startup_trials: 4}"), name="ok.yaml")
    assert load_study(ok).warnings == []


def test_bad_optimize_file_exits_2_with_one_line_per_problem(tmp_path):
    p = write_study(tmp_path, optimize(f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 4\n"
                                       "sampler: cma"))
    proc = subprocess.run(cli("run", str(p), "--out", str(tmp_path / "out")), env=cli_env(),
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"{p}:8: design.optimize.sampler: expected one of: tpe, cmaes, nsga2, random; got "
        "string 'cma'"]
    assert not (tmp_path / "out").exists()


# --- seeded trials --------------------------------------------------------------------------

SAMPLERS = {
    "tpe": ("sampler: {name: tpe, startup_trials: 4}", "objectives: {e_rms: minimize}"),
    "cmaes": ("sampler: {name: cmaes, population: 4}", "objectives: {e_rms: minimize}"),
    "nsga2": ("sampler: {name: nsga2, population: 4}",
              "objectives: {e_rms: minimize, u_max: minimize}"),
    "random": ("sampler: random", "objectives: {e_rms: minimize}"),
}


@pytest.mark.parametrize("sampler", sorted(SAMPLERS))
def test_a_seeded_optimisation_gives_the_same_trials_with_1_and_2_workers(tmp_path, sampler):
    how, objectives = SAMPLERS[sampler]
    body = optimize(f"""\
        parameters:
          k: {{low: 0.5, high: 8, scale: log}}
          x0: {{low: -1, high: 0.5}}
        {objectives}
        {how}
        trials: 12
        batch: 3
        seed: 7""")
    s = load_study(write_study(tmp_path, body))
    one = run_study(s, tmp_path / "one", workers=1, stream=None)
    two = run_study(s, tmp_path / "two", workers=2, stream=None)
    a, b = trials_of(tmp_path / "one"), trials_of(tmp_path / "two")
    assert [t[1] for t in a] == ["COMPLETE"] * 12
    assert a == b
    assert [r["id"] for r in one.runs] == [r["id"] for r in two.runs]
    # The trials asked together drew their own values (NSGA-II's children may repeat a
    # parent's value, so only the first batch, drawn at random, is all distinct there).
    ks = [t[2]["k"] for t in a]
    assert len(set(ks[:3])) == 3 and (sampler == "nsga2" or len(set(ks)) == 12)
    if sampler == "tpe":  # another seed, other trials
        s8 = load_study(write_study(tmp_path, body.replace("seed: 7", "seed: 8"), name="s8.yaml"))
        run_study(s8, tmp_path / "three", workers=2, stream=None)
        assert [t[2] for t in trials_of(tmp_path / "three")] != [t[2] for t in a]


def test_every_trial_is_an_ordinary_run_on_the_core_backend(tmp_path):
    p = write_study(tmp_path, """\
        parameters: {experiment.stop: 0.1}
        design:
          optimize:
            parameters:
              R: {sets: [controller.R_11, controller.R_22], low: 1.0e-14, high: 1.0e-6, scale: log}
              controller.h: {low: 0.005, high: 0.05}
            objectives: {e_rms: minimize}
            constraints: ["tau_max <= 5000"]
            sampler: {name: tpe, startup_trials: 3}
            trials: 8
            batch: 2
            baselines:
              printed: {R: 1.0e-8, controller.h: 0.01}
        metrics:
          e_rms: {type: rms_error, signals: [plant.q1, plant.q2],
                  references: [reference.q_ref1, reference.q_ref2]}
          tau_max: {type: max_control, signals: [controller.tau1, controller.tau2]}
        """, header="study: core-tune\nsystem: {backend: core, preset: arm-nominal-tight}\n")
    s = load_study(p)
    out = tmp_path / "out"
    outcome = run_study(s, out, workers=2, stream=None)
    run_study(s, tmp_path / "again", workers=1, stream=None)
    assert trials_of(out) == trials_of(tmp_path / "again")
    assert outcome.executed == 8 and outcome.n_ok == 8
    rec = json.loads((out / "optimization.json").read_text())
    assert rec["baselines"] == {"printed": 0}
    assert rec["trials"][0]["params"] == {"R": 1e-8, "controller.h": 0.01}
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [int(r["trial"]) for r in rows] == list(range(8))
    for t, row, e in zip(rec["trials"], rows, outcome.runs):
        run = read_run(out / row["file"])
        # Its file holds the trial number and the optimisation, and its parameters are
        # the trial's: R sets both diagonal entries.
        assert run.run["labels"]["trial"] == t["number"]
        assert json.loads(run.metadata["study"]["optimization"])["name"] == rec["optuna_study"]
        assert run.run["parameters"]["controller.R_11"] == t["params"]["R"]
        assert run.run["parameters"]["controller.R_22"] == t["params"]["R"]
        assert run.run["parameters"]["controller.h"] == t["params"]["controller.h"]
        assert run.run["parameters"]["experiment.stop"] == 0.1
        assert math.isclose(run.run["metrics"]["e_rms"], t["values"][0], rel_tol=0, abs_tol=0)
        assert float(row["e_rms"]) == t["values"][0]
        assert e["id"] == t["run_id"] == row["run_id"] == run.run["id"]
    # A second call finds every trial finished and runs nothing.
    assert run_study(s, out, workers=2, stream=None).executed == 0
    # Raising the number of trials continues the same optimisation: the first 8 stay.
    more = p.read_text().replace("trials: 8", "trials: 10")
    p.write_text(more)
    grown = run_study(load_study(p), out, workers=2, stream=None)
    assert grown.executed == 2 and trials_of(out)[:8] == trials_of(tmp_path / "again")


def test_constraints_are_respected_by_the_reported_best(tmp_path):
    # u_max = k on the toy system (u = k (r - x), x0 = 0, r = 1 at t = 0) and e_rms falls
    # with k: the unconstrained best has the largest k, the constrained one k <= 2.
    p = write_study(tmp_path, optimize("""\
        parameters: {k: {low: 0.5, high: 8, scale: log}}
        objectives: {e_rms: minimize}
        constraints: ["u_max <= 2"]
        sampler: {name: tpe, startup_trials: 6}
        trials: 16
        batch: 4"""))
    out = tmp_path / "out"
    run_study(load_study(p), out, workers=2, stream=None)
    rec = json.loads((out / "optimization.json").read_text())
    done = [t for t in rec["trials"] if t["state"] == "COMPLETE"]
    assert len(done) == 16
    infeasible = [t for t in done if t["metrics"]["u_max"] > 2]
    feasible = [t for t in done if t["metrics"]["u_max"] <= 2]
    assert infeasible and feasible
    assert [t["feasible"] for t in done] == [t["metrics"]["u_max"] <= 2 for t in done]
    assert min(done, key=lambda t: t["values"][0]) in infeasible  # the constraint bites
    (best,) = rec["best"]
    assert best == min(feasible, key=lambda t: t["values"][0])["number"]
    assert rec["trials"][best]["params"]["k"] <= 2
    # Optuna's own reading of the constraints (Trial.set_constraint) agrees.
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    st = optuna.load_study(study_name=rec["optuna_study"],
                           storage=JournalStorage(JournalFileBackend(str(out / "optuna.journal"))))
    assert st.best_trial.number == best
    assert {t.number: t.constraints for t in st.trials}[best] == {"u_max <= 2": pytest.approx(
        rec["trials"][best]["metrics"]["u_max"] - 2)}


def test_a_failed_trial_is_told_failed_and_the_optimisation_goes_on(tmp_path):
    # fail: 1 for x0 above 0 (a choice): half of the trials fail, the others run.
    p = write_study(tmp_path, optimize("""\
        parameters:
          k: {low: 0.5, high: 8}
          fail: {choices: [0, 1]}
        objectives: {e_rms: minimize}
        sampler: random
        trials: 8
        batch: 4"""))
    out = tmp_path / "out"
    outcome = run_study(load_study(p), out, workers=2, stream=None)
    rec = json.loads((out / "optimization.json").read_text())
    states = {t["number"]: (t["state"], t["params"]["fail"]) for t in rec["trials"]}
    assert {s for s, f in states.values() if f == 1} == {"FAIL"}
    assert {s for s, f in states.values() if f == 0} == {"COMPLETE"}
    assert outcome.n_failed == sum(f == 1 for _, f in states.values()) > 0
    assert all(r["error"] == "toy failure on purpose" for r in outcome.runs if r["status"] == "failed")
    (best,) = rec["best"]
    assert rec["trials"][best]["params"]["fail"] == 0


# --- Dask -------------------------------------------------------------------------------


@pytest.mark.slow  # a LocalCluster, and a fresh interpreter per run on it: 20-60 s
def test_dask_and_the_local_pool_give_the_same_trials(tmp_path):
    distributed = pytest.importorskip("distributed")
    p = write_study(tmp_path, optimize("""\
        parameters:
          k: {low: 0.5, high: 8, scale: log}
          gains: {choices: [low, high]}
        objectives: {e_rms: minimize}
        constraints: ["u_max <= 4"]
        sampler: {name: tpe, startup_trials: 2}
        trials: 4
        batch: 2"""))
    s = load_study(p)
    local = run_study(s, tmp_path / "local", workers=2, stream=None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster:  # a free port
        dsk = run_study(s, tmp_path / "dask", scheduler=cluster.scheduler_address, stream=None)
        with distributed.Client(cluster) as client:
            worker_pids = {str(pid) for pid in client.run(os.getpid).values()}
    assert trials_of(tmp_path / "dask") == trials_of(tmp_path / "local")
    assert [r["id"] for r in dsk.runs] == [r["id"] for r in local.runs] and dsk.n_ok == 4
    parents = set()
    for r in dsk.runs:
        fa, fb = read_run(tmp_path / "local" / r["file"]), read_run(tmp_path / "dask" / r["file"])
        np.testing.assert_array_equal(fa.signals["plant.x"], fb.signals["plant.x"])
        parents.add(fb.metadata["run"]["parent_pid"])
    assert parents <= worker_pids  # run by the cluster's workers, not by local processes


# --- the driver's own cost ------------------------------------------------------------


DRAWN = """\
    parameters:
      k: {{low: 0.5, high: 8, scale: log}}
      x0: {{low: -1, high: 0.5}}
      gains: {{choices: [low, high]}}
    {objectives}
    constraints: ["u_max <= 6"]
    {how}
    trials: 9
    batch: 3
    seed: 3
    baselines:
      start: {{k: 1, x0: 0, gains: low}}"""


@pytest.mark.parametrize("sampler", sorted(SAMPLERS))
def test_the_kept_sampler_draws_what_a_fresh_sampler_per_draw_draws(tmp_path, monkeypatch, sampler):
    # One sampler is kept and its random states are seeded before each draw; with
    # _random_states giving None, every draw makes a fresh sampler seeded the same way
    # (how it was done before): the trials must be the same.
    from taylor_npc.studies import optimize as opt_mod

    how, objectives = SAMPLERS[sampler]
    s = load_study(write_study(tmp_path, optimize(DRAWN.format(how=how, objectives=objectives))))
    made = []
    make = opt_mod.Optimization.make_sampler
    monkeypatch.setattr(opt_mod.Optimization, "make_sampler",
                        lambda self, seed: made.append(seed) or make(self, seed))
    run_study(s, tmp_path / "kept", workers=1, stream=None)
    assert len(made) == 1  # for the whole optimisation
    monkeypatch.setattr(opt_mod, "_random_states", lambda sampler: None)
    run_study(s, tmp_path / "fresh", workers=1, stream=None)
    assert len(made) > 1 + 9  # at least one per trial besides the kept one
    kept, fresh = trials_of(tmp_path / "kept"), trials_of(tmp_path / "fresh")
    assert [t[1] for t in kept] == ["COMPLETE"] * 9
    assert kept == fresh


def test_a_batch_s_later_trials_are_drawn_while_its_first_run_goes_on(tmp_path, monkeypatch):
    # 1 worker, batch 3: each batch's first trial is drawn and handed over, its other
    # two are drawn by a background thread meanwhile (started once the pool has handed
    # the first over: its worker is forked then, with no other thread) and run next. The trials are those of the same
    # optimisation drawn batch by batch before any of its runs (_Draws made synchronous).
    import threading

    from taylor_npc.studies import optimize as opt_mod
    from taylor_npc.studies import runner as runner_mod

    how, objectives = SAMPLERS["tpe"]
    s = load_study(write_study(tmp_path, optimize(DRAWN.format(how=how, objectives=objectives))))
    events = []
    ask = opt_mod._ask_batch
    monkeypatch.setattr(opt_mod, "_ask_batch", lambda ost, o, numbers, *a: events.append(
        ("ask", list(numbers), threading.current_thread() is threading.main_thread()))
        or ask(ost, o, numbers, *a))
    call = runner_mod._Batches.__call__
    monkeypatch.setattr(runner_mod._Batches, "__call__", lambda self, tasks: events.append(
        ("run", [t.run.labels["trial"] for t in tasks])) or call(self, tasks))
    outcome = run_study(s, tmp_path / "overlap", workers=1, stream=None)
    asks = [(e[1], e[2]) for e in events if e[0] == "ask"]
    assert asks == [([0], True), ([1, 2], False), ([3], True), ([4, 5], False), ([6], True),
                    ([7, 8], False)]
    # each batch's first trial is handed over alone; the other two join its call once
    # drawn (a worker free takes one at once) or, drawn after it ended, run in the next
    calls = [e[1] for e in events if e[0] == "run"]
    assert [c for c in calls if len(c) == 1] == [[0], [3], [6]]
    assert all(c in ([0], [1, 2], [3], [4, 5], [6], [7, 8]) for c in calls)
    rec = json.loads((tmp_path / "overlap" / "optimization.json").read_text())
    drv = rec["driver"]
    assert drv["trials"] == 9 and drv["overhead_s"] > 0 and drv["cpu_s"] > 0
    # One worker: the runs follow each other, all inside the time some run was in flight.
    assert drv["execute_s"] >= sum(r["timings"]["total_s"] for r in outcome.runs)

    class Now(threading.Thread):  # the background draws made at once, in this thread
        failed = False

        def __init__(self, draw, start=True):
            super().__init__()
            self._result = draw()

        def join(self, timeout=None, raise_error=True):
            return self._result

    monkeypatch.setattr(opt_mod, "_Draws", Now)
    events.clear()
    run_study(s, tmp_path / "serial", workers=1, stream=None)
    assert all(e[2] for e in events if e[0] == "ask")
    assert trials_of(tmp_path / "overlap") == trials_of(tmp_path / "serial")


def test_a_fault_in_the_background_draws_stops_the_study_and_a_rerun_resumes_it(tmp_path, monkeypatch):
    import threading

    from taylor_npc.studies import optimize as opt_mod

    how, objectives = SAMPLERS["tpe"]
    s = load_study(write_study(tmp_path, optimize(DRAWN.format(how=how, objectives=objectives))))
    run_study(s, tmp_path / "whole", workers=1, stream=None)
    ask, calls = opt_mod._ask_batch, []

    def failing(ost, o, numbers, *a):
        if threading.current_thread() is not threading.main_thread():
            calls.append(list(numbers))
            if len(calls) == 3:  # the draws of trials 7 and 8
                raise RuntimeError("a fault in the background draws")
        return ask(ost, o, numbers, *a)

    monkeypatch.setattr(opt_mod, "_ask_batch", failing)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="a fault in the background draws"):
        run_study(s, out, workers=1, stream=None)
    assert calls == [[1, 2], [4, 5], [7, 8]]
    # Trials 0-5 told, 6 asked and run; the journal is whole and Optuna reads it.
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    (st,) = optuna.get_all_study_summaries(JournalStorage(JournalFileBackend(str(out / "optuna.journal"))))
    assert st.n_trials == 7
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.mcap")}
    assert len(kept) == 7
    monkeypatch.setattr(opt_mod, "_ask_batch", ask)
    assert run_study(s, out, workers=1, stream=None).executed == 2  # trials 7 and 8
    assert trials_of(out) == trials_of(tmp_path / "whole")
    assert {k: (out / "runs" / k).stat().st_mtime_ns for k in kept} == kept


def test_a_journal_that_is_a_fifo_is_refused_not_waited_on(tmp_path):
    p = write_study(tmp_path, optimize(f"{K}\nobjectives: {{e_rms: minimize}}\ntrials: 2"))
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "optuna.journal")
    proc = subprocess.run(cli("run", str(p), "--out", str(out)), env=cli_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr  # as for a journal Optuna cannot read
    assert proc.stderr.strip().splitlines()[-1] == (
        f"taylor-npc run: {out / 'optuna.journal'}: the optimiser's journal is a FIFO "
        "(named pipe), not a regular file; move it away to start afresh")
    assert "Traceback" not in proc.stderr


def _journal_study(out):
    """The optimisation of ``out`` as Optuna reads it afresh from the journal file."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return optuna.load_study(
        study_name=json.loads((out / "optimization.json").read_text())["optuna_study"],
        storage=JournalStorage(JournalFileBackend(str(out / "optuna.journal"))))


def _logged(monkeypatch, events):
    """Log the driver's asks (with the journal's completed trials at that moment) and
    the outcomes the local pool yields, early and final, by trial, as they come."""
    from taylor_npc.studies import optimize as opt_mod
    from taylor_npc.studies import runner as runner_mod

    import threading

    ask = opt_mod._ask_batch

    def asking(ost, o, numbers, *a):
        backend = ost._storage._backend
        if threading.current_thread() is threading.main_thread():
            backend.flush()  # as any flush would: what the journal holds back stays out
        # the index on disk never says a trial is complete before its run file is
        record = Path(backend._path).with_name("optimization.json")
        if record.exists():
            for t in json.loads(record.read_text())["trials"]:
                if t["state"] == "COMPLETE":
                    assert (record.parent / "runs" / f"{t['run_id']}.mcap").exists(), t
        done = set()
        for line in open(backend._path):
            d = json.loads(line)
            if d.get("op_code") == 6 and d.get("state") == 1:  # SET_TRIAL_STATE_VALUES, COMPLETE
                done.add(d["trial_id"])
        events.append(("ask", list(numbers), sorted(done)))
        return ask(ost, o, numbers, *a)

    monkeypatch.setattr(opt_mod, "_ask_batch", asking)
    call = runner_mod._Batches.__call__

    def calling(self, tasks):
        trial = {t.run.id: t.run.labels["trial"] for t in tasks}

        def gen():
            for out in call(self, tasks):
                if out is not None:
                    events.append(("early" if out.get("early") else "final", trial[out["id"]]))
                yield out
                # (tasks the driver added to the queue meanwhile, before the pool takes them)
                trial.update({t.run.id: t.run.labels["trial"] for t in tasks})
        return gen()

    monkeypatch.setattr(runner_mod._Batches, "__call__", calling)


def test_the_next_batch_is_drawn_while_the_last_file_is_written(tmp_path, monkeypatch):
    # 1 worker, batch 3. A run's outcome comes early (metrics known, file not written)
    # and then final. Once a batch's last trial is told from its early outcome, the next
    # batch's first trial is asked at once, before the final outcome, and the journal
    # holds that tell back meanwhile (the file must not say a trial is complete before
    # its run file is). The trials are those of the same optimisation without early
    # outcomes.
    from taylor_npc.studies import runner as runner_mod

    how, objectives = SAMPLERS["tpe"]
    s = load_study(write_study(tmp_path, optimize(DRAWN.format(how=how, objectives=objectives))))
    events: list[tuple] = []
    _logged(monkeypatch, events)
    run_study(s, tmp_path / "ahead", workers=1, stream=None)
    kinds = [e for e in events if e[0] != "ask" or e[1] in ([3], [6])]
    for first, last in ((3, 2), (6, 5)):
        ask = next(i for i, e in enumerate(kinds) if e[0] == "ask" and e[1] == [first])
        assert kinds[ask - 1] == ("early", last) and kinds[ask + 1] == ("final", last)
        # (trial ids are trial numbers here: one study in the journal) the trials before
        # are in the file as complete, not the one whose file is being written
        assert kinds[ask][2] == list(range(last))
        # once it is written, the next batch's other trials are drawn with it in the file
        (rest,) = [e for e in events if e[0] == "ask" and e[1] == [first + 1, first + 2]]
        assert rest[2] == list(range(first))
    rec = json.loads((tmp_path / "ahead" / "optimization.json").read_text())
    assert rec["driver"]["drawn_ahead"] == 2
    monkeypatch.setattr(runner_mod._Batches, "early", property(lambda self: False))
    events.clear()
    run_study(s, tmp_path / "plain", workers=1, stream=None)
    # early outcomes ignored: trial 3 is asked once trial 2's file is written
    kinds = [e for e in events if e[0] != "ask" or e[1] == [3]]
    ask = next(i for i, e in enumerate(kinds) if e[0] == "ask")
    assert kinds[ask - 1] == ("final", 2)
    assert json.loads((tmp_path / "plain" / "optimization.json").read_text()
                      )["driver"]["drawn_ahead"] == 0
    assert trials_of(tmp_path / "ahead") == trials_of(tmp_path / "plain")


@pytest.mark.parametrize("how", ["raise", "exit"])
def test_a_file_that_fails_after_its_early_outcome_rewinds_the_tells(tmp_path, monkeypatch, how):
    # Trial 5, the last of its batch, is told early and trial 6 drawn ahead; then its
    # file fails (the writer raises, or its worker dies): the held tells and the draw
    # ahead are forgotten, trial 5 is told FAIL as its file says, and trial 6 is drawn
    # again from that. The trials equal those of the same fault without early outcomes,
    # and the journal read afresh equals the record.
    from taylor_npc.studies import runner as runner_mod

    how_s, objectives = SAMPLERS["tpe"]
    s = load_study(write_study(tmp_path, optimize(DRAWN.format(how=how_s, objectives=objectives))))
    monkeypatch.setenv("TOY_WRITE_FAULT", f"5:{how}")  # (tests/toy_system.py)
    events: list[tuple] = []
    _logged(monkeypatch, events)
    out = tmp_path / "ahead"
    outcome = run_study(s, out, workers=1, stream=None)
    asks6 = [i for i, e in enumerate(events) if e[0] == "ask" and e[1] == [6]]
    assert len(asks6) == 2 and events[asks6[0] - 1] == ("early", 5)  # drawn ahead, then again
    trials = trials_of(out)
    assert [t[1] for t in trials] == ["COMPLETE"] * 5 + ["FAIL"] + ["COMPLETE"] * 3
    (failed,) = [r for r in outcome.runs if r["status"] == "failed"]
    assert failed["labels"]["trial"] == 5
    assert ("runner error: RuntimeError: the writer failed on purpose" if how == "raise"
            else "worker process died") in failed["error"]
    assert read_run(out / failed["file"]).metadata["run"]["status"] == "failed"
    fresh = _journal_study(out)
    assert [(t.number, t.state.name, t.params, t.values) for t in fresh.trials] == [
        (n, state, params, values) for n, state, params, values in trials]
    monkeypatch.setattr(runner_mod._Batches, "early", property(lambda self: False))
    run_study(s, tmp_path / "plain", workers=1, stream=None)
    assert trials_of(tmp_path / "plain") == trials


def test_a_rerun_keeps_the_timings_measured_after_each_file_was_written(tmp_path):
    # The journal records of each trial's run the timings its run file holds (a trial
    # told from its early outcome has no others yet); write_s and total_s stay in the
    # index, and a rerun that runs nothing keeps them from it.
    p = write_study(tmp_path, optimize("""\
        parameters: {k: {low: 0.5, high: 8, scale: log}}
        objectives: {e_rms: minimize}
        sampler: random
        trials: 4
        batch: 2"""))
    out = tmp_path / "out"
    first = run_study(load_study(p), out, workers=1, stream=None)
    assert all({"write_s", "total_s"} <= set(r["timings"]) for r in first.runs)
    for t in _journal_study(out).trials:
        kept = t.user_attrs["run"]["timings"]
        assert "write_s" not in kept and "total_s" not in kept and kept["run_s"] > 0
        rec = read_run(out / "runs" / f"{t.user_attrs['run']['id']}.mcap").metadata["run"]
        assert json.loads(rec["timings"]) == kept
    again = run_study(load_study(p), out, workers=1, stream=None)
    assert again.executed == 0
    assert [r["timings"] for r in again.runs] == [r["timings"] for r in first.runs]
