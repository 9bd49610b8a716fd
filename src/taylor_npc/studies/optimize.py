"""Optimisation studies: Optuna chooses the trials of an ``optimize`` design while it runs.

Study file::

    design:
      optimize:
        parameters:                        # what the optimiser varies
          R: {sets: [controller.R_11, controller.R_22], low: 1.0e-14, high: 1.0e-8, scale: log}
          controller.theta: {low: 10, high: 200}
          controller.observer_substeps: {low: 1, high: 8, type: int}
          mismatch: {choices: [nominal, paper]}
        objectives: {e_ss: minimize}       # metrics of the study, each with a direction
        constraints: ["tau_max <= 1000"]   # on metrics of the study
        trials: 40
        batch: 4                           # trials asked together (default 4)
        sampler: tpe                       # tpe | cmaes | nsga2 | random, or {name, startup_trials, population}
        seed: 0                            # default: the study's seed
        baselines:                         # the first trials, compared with the best in the report
          printed: {R: 1.0e-8, controller.theta: 50, controller.observer_substeps: 1, mismatch: paper}

Every trial is an ordinary run of the study: its run id comes from its complete
parameter values (a trial with the values of an archived run reuses that run's file),
it executes on the same executors (local pool, Dask), is archived in ``runs/<id>.mcap``
(its ``run`` record labels it with the trial number, its ``study`` record carries the
optimisation) and is a row of ``summary.csv``. The optimiser's state is Optuna's
journal ``DIR/optuna.journal`` (``optuna-dashboard DIR/optuna.journal`` shows it; the
runner keeps it in memory and appends it once a batch is asked and once it is told);
``DIR/optimization.json`` is the derived index the report reads (trials, feasibility,
the best trial or the Pareto front, parameter importances).

Determinism and resumption
--------------------------
Optuna's samplers keep their random state in memory, so a process that resumes a study
would not continue the random stream of the one that was killed. Here every draw is
reproducible from the journal instead:

* trials are asked ``batch`` at a time, run (in parallel), then told in trial-number
  order; the next batch is asked only when the whole batch is told, and no trial of a
  batch is told before all of them are asked (the later trials of a batch are drawn
  in a background thread while its first runs go on, one per worker: the draws are
  those of the whole batch asked before any run);
* each draw is made as by a sampler made afresh with a seed derived from (seed, trial
  number, what it draws: the joint sample, or one parameter): one sampler is kept and
  its random states are seeded so before each draw. A suggestion then depends only on
  the seed, its trial number and the trials told (and asked) before it; never on
  timing, the number of workers, the executor or the process that asks;
* on a restart, a trial left ``RUNNING`` is completed from its run file when the run
  finished, else its run (same parameters, same trial number) is executed again; a
  trial whose parameters were being drawn at the kill gets the rest of them, drawn as
  they would have been.

The trials of an uninterrupted and of an interrupted-and-resumed optimisation are
therefore the same, on the local pool and on Dask, with any number of workers
(``tests/studies/test_optimize*.py``). What does change them: the batch size, a run
that fails by the wall-clock limit (``executor.run_timeout`` depends on the machine),
and other versions of Optuna or numpy.

A change of the study's inputs (system, FMUs, fixed parameters, metrics, any key of
``optimize`` but ``trials``) starts another Optuna study in the same journal, named by
a hash of those inputs; its trials reuse the archived runs whose ids they hit. Raising
``trials`` continues the same optimisation.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import time
import warnings
import zlib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from ..common.collector import frozen_heap
from ..common.files import file_kind, open_regular
from ..common.records import canonical_json, jsonable
from .designs import OPTIMIZE, Constraint, parse_constraint, trial_case
from .errors import StudyDirError
from .execute import Outcome, RunTask
from .index import (StudyOutcome, atomic_write_text, entry, kept_timings, previous_timings,
                    scan_finished, write_index)
from .plan import PlannedRun, fmu_hashes, planned_fmus, run_id
from .progress import Progress
from .schema import DEFAULT_BATCH, Study

__all__ = ["JOURNAL", "RECORD", "Optimization", "is_optimization", "run_optimization",
           "read_record", "summary_lines"]

#: Optuna's journal (the optimiser's state) in the output folder.
JOURNAL = "optuna.journal"
#: Timings measured after a run's file is written: in the index, not in the journal.
AFTER_WRITE = ("write_s", "total_s")
#: The optimisation's index, rebuilt from the journal after every batch.
RECORD = "optimization.json"

_DEFAULT_STARTUP = {"tpe": 10, "cmaes": 1}
_DEFAULT_POPULATION = {"nsga2": 50}


def is_optimization(study: Study) -> bool:
    """True for a study whose design is ``optimize``."""
    return OPTIMIZE in study.design


@dataclass(frozen=True)
class Optimization:
    """The ``optimize`` design of a validated study.

    Attributes
    ----------
    parameters : dict
        Name -> range or choices, as in the study file.
    objectives : list of (metric, direction)
    constraints : list of Constraint
    trials, batch, seed : int
    sampler : str
        ``tpe``, ``cmaes``, ``nsga2`` or ``random``.
    sampler_options : dict
        ``startup_trials``, ``population`` as given.
    baselines : dict
        Name -> values of every parameter; the first trials, in this order.
    """

    parameters: dict[str, dict[str, Any]]
    objectives: list[tuple[str, str]]
    constraints: list[Constraint]
    trials: int
    batch: int
    sampler: str
    sampler_options: dict[str, int]
    seed: int
    baselines: dict[str, dict[str, Any]]

    @classmethod
    def of(cls, study: Study) -> "Optimization":
        body = study.design[OPTIMIZE]
        sampler = body.get("sampler", "tpe")
        name = sampler["name"] if isinstance(sampler, dict) else sampler
        options = {k: int(v) for k, v in sampler.items() if k != "name"} if isinstance(sampler, dict) else {}
        constraints = [parse_constraint(c) for c in body.get("constraints") or []]
        assert all(c is not None for c in constraints)  # validated by the schema
        return cls(dict(body["parameters"]), list(body["objectives"].items()), constraints,
                   int(body["trials"]), int(body.get("batch", DEFAULT_BATCH)), name, options,
                   int(body.get("seed", study.seed)), dict(body.get("baselines") or {}))

    @property
    def directions(self) -> list[str]:
        return [d for _, d in self.objectives]

    def settings(self) -> dict[str, Any]:
        """Everything that decides the trials (``trials`` only decides how many)."""
        return {"parameters": self.parameters, "objectives": self.objectives,
                "constraints": [c.text for c in self.constraints], "batch": self.batch,
                "sampler": self.sampler, "sampler_options": self.sampler_options,
                "seed": self.seed, "baselines": self.baselines}

    def study_name(self, study: Study) -> str:
        """The Optuna study: the study's name and a hash of every input of its trials."""
        metrics = {k: {kk: vv for kk, vv in m.items() if kk != "description"}
                   for k, m in study.metrics.items()}
        inputs = {"system": study.system.identity(), "fmus": fmu_hashes(study),
                  "parameters": study.parameters, "run_seed": study.seed,
                  "metrics": metrics, "optimize": self.settings()}
        digest = hashlib.sha256(canonical_json(inputs).encode()).hexdigest()[:12]
        return f"{study.name}-{digest}"

    def make_sampler(self, seed: int) -> Any:
        """A new Optuna sampler of this kind with this seed."""
        import optuna

        opts = self.sampler_options
        if self.sampler == "tpe":
            return optuna.samplers.TPESampler(
                seed=seed, n_startup_trials=opts.get("startup_trials", _DEFAULT_STARTUP["tpe"]))
        if self.sampler == "cmaes":
            return optuna.samplers.CmaEsSampler(
                seed=seed, n_startup_trials=opts.get("startup_trials", _DEFAULT_STARTUP["cmaes"]),
                popsize=opts.get("population"), warn_independent_sampling=False)
        if self.sampler == "nsga2":
            return optuna.samplers.NSGAIISampler(
                seed=seed, population_size=opts.get("population", _DEFAULT_POPULATION["nsga2"]))
        return optuna.samplers.RandomSampler(seed=seed)

    def suggest(self, trial: Any) -> dict[str, Any]:
        """Draw (or read back, for a baseline or a value already drawn) every parameter."""
        out = {}
        for name, spec in self.parameters.items():
            if "choices" in spec:
                out[name] = trial.suggest_categorical(name, list(spec["choices"]))
            elif spec.get("type") == "int":
                out[name] = trial.suggest_int(name, int(spec["low"]), int(spec["high"]),
                                              step=int(spec.get("step", 1)),
                                              log=spec.get("scale") == "log")
            else:
                out[name] = trial.suggest_float(name, float(spec["low"]), float(spec["high"]),
                                                step=spec.get("step"),
                                                log=spec.get("scale") == "log")
        return out


def _replayable_sampler(opt: Optimization) -> Any:
    """The study's sampler: every draw made as by a fresh sampler seeded from (seed, trial
    number, what is drawn), so that a suggestion is the same in any process.

    One sampler of the study's kind is kept and its random states are seeded before each
    draw with the seed a fresh one would get: the draws are those of a fresh sampler per
    draw (all a sampler keeps besides its random states is derived from the trials: the
    intersection search space, NSGA-II's generations, CMA-ES's state in the trials'
    attributes), for a fraction of the cost (making a TPE sampler and its two random
    states took 0.5 ms, about four of them per trial).
    """
    from optuna.samplers import BaseSampler

    class Replayable(BaseSampler):
        def __init__(self) -> None:
            self._kept = opt.make_sampler(opt.seed)
            self._states = _random_states(self._kept)
            self._seeded: tuple[int, str] | None = None
            self._joint: Any = self._kept

        def _fresh(self, number: int, what: str) -> Any:
            state = np.random.SeedSequence([opt.seed, number, zlib.crc32(what.encode())])
            seed = int(state.generate_state(1)[0])
            self._seeded = (number, what)
            if self._states is None:  # a sampler with random states of another kind
                return opt.make_sampler(seed)
            for rng in self._states:
                rng.seed(seed)  # = np.random.RandomState(seed), as a fresh sampler's
            return self._kept

        def infer_relative_search_space(self, study, trial):
            self._joint = self._fresh(trial.number, "relative")
            return self._joint.infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            # The search space and the joint sample of a trial come from one sampler (some
            # samplers keep what the first computed for the second), seeded once.
            if self._seeded != (trial.number, "relative"):
                self._joint = self._fresh(trial.number, "relative")
            return self._joint.sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self._fresh(trial.number, f"param:{param_name}").sample_independent(
                study, trial, param_name, param_distribution)

        def before_trial(self, study, trial):
            self._fresh(trial.number, "before").before_trial(study, trial)

        def after_trial(self, study, trial, state, values):
            with warnings.catch_warnings():
                # CMA-ES says it does not use constraints; the docs say so once.
                warnings.filterwarnings("ignore", message="Constraints have been set")
                self._fresh(trial.number, "after").after_trial(study, trial, state, values)

        def reseed_rng(self) -> None:
            pass  # every draw is seeded from the trial number already

    return Replayable()


def _random_states(sampler: Any) -> list[np.random.RandomState] | None:
    """The random states of an Optuna sampler and of the samplers it holds (TPE's and
    CMA-ES's random sampler for the start-up trials, NSGA-II's crossover's), each once;
    None when it holds a generator this module cannot seed (then every draw makes a
    fresh sampler)."""
    from optuna.samplers._lazy_random_state import LazyRandomState

    found: dict[int, np.random.RandomState] = {}
    seen: set[int] = set()

    def walk(obj: Any) -> bool:
        if id(obj) in seen:
            return True
        seen.add(id(obj))
        if isinstance(obj, LazyRandomState):
            found.setdefault(id(obj.rng), obj.rng)
            return True
        if isinstance(obj, (np.random.RandomState, np.random.Generator, np.random.BitGenerator)):
            return False
        if not type(obj).__module__.startswith("optuna.") or not hasattr(obj, "__dict__"):
            return True
        return all(walk(v) for _, v in sorted(vars(obj).items()))

    return list(found.values()) if walk(sampler) and found else None


# --- the journal --------------------------------------------------------------------------


def _repair_journal(path: Path) -> None:
    """Make the journal of a killed runner appendable again.

    The runner holds the output folder's lock, so no one else writes the journal: a
    lock file of Optuna's is stale (a kill inside an append; Optuna would wait 30 s for
    it), and a last line without its newline is a write the kill cut short (Optuna skips
    it when reading, but the next append would join it into an invalid line).
    """
    lock = path.with_name(path.name + ".lock")
    if os.path.lexists(lock):
        os.unlink(lock)
    if path.exists():
        kind = file_kind(os.stat(path).st_mode)
        if kind is not None:  # reading a FIFO would wait for ever
            raise StudyDirError(f"{path}: the optimiser's journal is {kind}, not a regular "
                                "file; move it away to start afresh")
        with open(path, "r+b") as f:
            data = f.read()
            if data and not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)


def _journal_backend(path: Path) -> Any:
    """Optuna's journal file, kept in memory and appended in bursts.

    Optuna's file backend takes its lock file, opens, writes and ``fsync``s the file for
    every entry (about ten per trial), and reads the file again after each one; this one
    reads the file once, keeps every entry as written, and appends the new ones by
    :meth:`flush` in one write (the runner flushes once a batch is asked, once it is
    told, and when it stops). Without Optuna's lock file: the output folder's lock makes
    this runner the journal's only writer, and its readers (Optuna's file backend,
    optuna-dashboard) take no lock (a lock and unlock cost four times the write).
    Entries are written in the order Optuna made them, so the file is always a prefix of
    what an uninterrupted runner writes: a kill loses at most the entries since the last
    flush, which a rerun makes again with the same values (a trial whose run file was
    written is completed from it). Without an ``fsync`` only a crash of the machine loses
    more, as it can the last run files (``archive.write_run`` does not fsync either).

    :meth:`hold` keeps the entries made from then on out of the file (the tells of
    trials whose run files are still being written, and what is drawn after them) until
    :meth:`release`; :meth:`rollback` forgets them, so that the file never says a trial
    is complete before its run file is.
    """
    from optuna.storages.journal import BaseJournalBackend

    class Journal(BaseJournalBackend):
        def __init__(self) -> None:
            self._path = str(path)
            if path.exists():
                with open_regular(path) as f:
                    data = f.read()
            else:
                data = b""
            # every entry, as written (_repair_journal left whole lines)
            self._lines: list[bytes] = data.split(b"\n")[:-1]
            self._written = len(self._lines)
            self._held: int | None = None  # entries from this one on are held back
            if not path.exists():
                path.touch()

        def hold(self) -> None:
            if self._held is None:
                self._held = len(self._lines)

        def release(self) -> None:
            self._held = None

        @property
        def held(self) -> bool:
            return self._held is not None

        def rollback(self) -> None:
            """Forget the entries held back (none of them is in the file)."""
            if self._held is not None:
                del self._lines[self._held:]
                self._held = None

        def read_logs(self, log_number_from: int) -> list[dict[str, Any]]:
            # As Optuna's file backend: an invalid last line is skipped (a write cut
            # short), an invalid line before another is an error. Each entry is decoded
            # from its text, so Optuna sees what a reader of the file sees.
            out = []
            lines = self._lines[log_number_from:]
            for i, line in enumerate(lines):
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    if i + 1 < len(lines):
                        raise
            return out

        def append_logs(self, logs: list[dict[str, Any]]) -> None:
            self._lines.extend(json.dumps(log, separators=(",", ":")).encode("utf-8")
                               for log in logs)

        def flush(self) -> None:
            """Append the entries made since the last flush, and not held, to the file."""
            upto = len(self._lines) if self._held is None else self._held
            if self._written >= upto:
                return
            text = b"\n".join(self._lines[self._written:upto]) + b"\n"
            with open(self._path, "ab") as f:
                f.write(text)
            self._written = upto

    return Journal()


def _open_study(out_dir: Path, opt: Optimization, study: Study) -> tuple[Any, Any, Any, str]:
    """Optuna's study of this optimisation, made when new; (study, storage, journal
    backend, study name)."""
    import optuna
    from optuna.storages import JournalStorage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    journal = out_dir / JOURNAL
    _repair_journal(journal)
    name = opt.study_name(study)
    try:
        backend = _journal_backend(journal)
        storage = JournalStorage(backend)
        ost = optuna.create_study(storage=storage, study_name=name, directions=opt.directions,
                                  sampler=_replayable_sampler(opt), load_if_exists=True)
    except (ValueError, KeyError, TypeError) as exc:
        raise StudyDirError(f"{journal}: cannot read the optimiser's journal "
                            f"({type(exc).__name__}: {exc}); move it away to start afresh") from None
    if "taylor_npc" not in ost.user_attrs:
        # A new optimisation (or one killed while it was being set up: each step is one
        # journal entry, so it is completed here).
        if len(ost.metric_names or []) != len(opt.objectives):
            with warnings.catch_warnings():  # "experimental" since Optuna 3.2
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                ost.set_metric_names([m for m, _ in opt.objectives])
        present = {t.user_attrs.get("baseline") for t in ost.get_trials(deepcopy=False)}
        for bname, values in opt.baselines.items():
            if bname not in present:
                ost.enqueue_trial(values, user_attrs={"baseline": bname})
        ost.set_user_attr("taylor_npc", {"study": study.name, "file": study.path.name,
                                         **jsonable(opt.settings())})
    backend.flush()
    return ost, storage, backend, name


# --- the driver ---------------------------------------------------------------------------


def run_optimization(study: Study, out_dir: Path, runs_dir: Path,
                     execute: Callable[[list[RunTask]], Iterator[Outcome | None]],
                     make_tasks: Callable[[list[PlannedRun]], list[RunTask]],
                     metrics_from_file: Callable[[Path, str], dict[str, float]],
                     retry_failed: bool, stream: IO[str] | None, t_start: float) -> StudyOutcome:
    """Run an ``optimize`` study until it has ``trials`` finished trials.

    Called by :func:`taylor_npc.studies.runner.run_study` with the output folder
    prepared and locked; the runner's executors run the trials.

    Parameters
    ----------
    study : Study
    out_dir, runs_dir : Path
    execute : callable
        ``execute(tasks)`` runs the tasks on the runner's executor and yields their
        outcomes (and None while waiting). Its attribute ``n``, when it has one, is the
        number of runs it makes at once: the first ``n`` trials of a batch are drawn
        and started, the batch's others drawn while those run (without it, every
        batch is drawn whole before its runs). Its attribute ``early``, when true, says
        that it yields None once the first tasks are handed over, yields each outcome
        early (``"early": True``) before the run's file is written, and takes a deque
        of tasks that may grow while it runs (the batch's later trials join the first
        as soon as they are drawn): then the next batch's first trials are drawn
        while the last files of a batch are written (see ``run``).
    make_tasks : callable
        The runner's tasks of planned runs (attachments, provenance).
    metrics_from_file : callable
        ``(path, status) -> metrics`` of an archived run under the study's metrics.
    retry_failed : bool
        Has no effect: a failed trial is part of the optimiser's history.
    stream : text stream or None
    t_start : float
        ``time.monotonic()`` when the study started.

    Returns
    -------
    StudyOutcome
        One entry per trial, in trial order (labels ``trial`` and the parameters).
    """
    from optuna.trial import Trial, TrialState

    t_open = time.perf_counter()
    opt = Optimization.of(study)
    study_copy = out_dir / "study.yaml"
    if not study_copy.exists() or study_copy.read_text(encoding="utf-8") != study.text:
        atomic_write_text(study_copy, study.text)
    ost, storage, journal, name = _open_study(out_dir, opt, study)
    study_id = storage.get_study_id_from_name(name)
    if stream is not None:
        others = [s.study_name for s in storage.get_all_studies() if s.study_name != name]
        if others:
            stream.write(f"note: {out_dir / JOURNAL} also holds {len(others)} earlier "
                         f"optimisation(s) of other inputs; this one is {name!r}\n")
        if retry_failed:
            stream.write("note: --retry-failed does not apply to an optimisation: a failed "
                         "trial is part of the optimiser's history\n")
    defaults = {k: float(v) for k, v in study.system.parameters().items()}
    identity = study.system.identity()
    finished = scan_finished(runs_dir)
    # the optimisation, as every trial's run file records it
    record = canonical_json({"name": name, "storage": JOURNAL, **opt.settings()})
    fmu_cache: dict[tuple, dict[str, Any]] = {}
    plans: dict[int, PlannedRun] = {}  # by trial number

    def planned(number: int, values: Mapping[str, Any], keep: bool = True) -> PlannedRun:
        case = trial_case(opt.parameters, values, study.groups)
        set_values = {**study.parameters, **case.parameters}
        full = {**defaults, **set_values}
        fmus = planned_fmus(study.system, full, fmu_cache)  # the files this run loads
        rid = run_id(identity, {n: f.sha256 for n, f in fmus.items()}, full, study.seed)
        pr = PlannedRun(rid, full, set_values, {"trial": number, **case.labels}, study.seed,
                        fmus)
        if keep:
            plans[number] = pr
        return pr

    known: dict[str, Outcome] = {}  # outcomes of the runs seen by this process, by id
    entries: dict[int, dict[str, Any]] = {}
    before = previous_timings(out_dir)  # write_s, total_s: in neither journal nor run file
    for t in ost.get_trials(deepcopy=False):
        if t.state.is_finished() and set(t.params) == set(opt.parameters):
            a = t.user_attrs.get("run", {})
            pr = planned(t.number, t.params)
            entries[t.number] = entry(pr, a.get("status", "failed"), a.get("error", ""),
                                      _decode(a.get("metrics", {})),
                                      kept_timings(a.get("timings", {}), before.get(pr.id, {})))

    written = {"at": -math.inf, "every": 1.0}

    def view() -> tuple[dict[int, dict[str, Any]], list[PlannedRun], dict[str, float]]:
        """What the index is made of, as it is now."""
        return dict(entries), list(plans.values()), dict(driver)

    def index(final: bool = False, of: tuple | None = None) -> None:
        # The index can always be rebuilt from the journal and the run files: between
        # batches it is rewritten at most every second, or every 20 times its own
        # write time (a long optimisation's index takes a while), and at the end; in a
        # batch whose later trials are drawn in the background, by the background
        # thread after them, from the ``view`` of the moment its first runs started.
        if not final and time.monotonic() - written["at"] < written["every"]:
            return
        t0 = time.monotonic()
        now, runs, drv = of or view()
        journal.flush()  # the index does not run ahead of the journal
        write_index(study, out_dir, [now[n] for n in sorted(now)], runs)
        atomic_write_text(out_dir / RECORD, json.dumps(
            jsonable(_record(ost, opt, study, now, drv, final)), indent=1) + "\n")
        written["at"] = time.monotonic()
        written["every"] = max(1.0, 20.0 * (written["at"] - t0))

    n_done0 = sum(t.state.is_finished() for t in ost.get_trials(deepcopy=False))
    progress = Progress(max(opt.trials, n_done0), min(n_done0, opt.trials), stream)
    executed = 0
    # The system's FMUs for the study's own values resolved (the twins it selects, their
    # hashes) as a sweep's planning does before its runs: part of opening the study
    # (``startup_s``), not of the first trial (26 ms for the native twins of the arm).
    planned_fmus(study.system, {**defaults, **study.parameters}, fmu_cache)
    # The driver's cost: ``overhead_s`` is its wall time with no run of the batch in
    # flight (the executor waits for it: the first draws of a batch, the last tells, the
    # index), ``overhead_cpu_s`` the CPU time of its main thread then (what a loaded
    # machine does not inflate), ``cpu_s`` the CPU time of all it does, including while
    # runs are in flight (the later draws of a batch, the earlier tells).
    driver = {"trials": 0, "overhead_s": 0.0, "overhead_cpu_s": 0.0, "execute_s": 0.0,
              "execute_cpu_s": 0.0, "cpu_s": 0.0, "startup_s": time.perf_counter() - t_open,
              "drawn_ahead": 0}
    # The runs the executor makes at once (the runner's executor says so); 0: unknown.
    width = int(getattr(execute, "n", 0) or 0)
    # Whether the executor announces each outcome before the run's file is written (the
    # local pool): then the next batch's first trials are drawn while the last runs of
    # this one are written (see ``run``).
    announced = bool(getattr(execute, "early", False))
    drawing: _Draws | None = None
    ahead: _Ahead | None = None  # the next batch's first trials, drawn ahead
    started = False  # whether the executor has run tasks

    def prepare(nums: Sequence[int]) -> tuple[dict[int, PlannedRun], dict[str, Outcome],
                                              list[RunTask]]:
        """The planned runs of the trials ``nums`` (asked), by number, the outcomes known
        of them, and the tasks of the others. Changes nothing of the driver's (it may run
        beside the executor, in the background)."""
        new = {t.number: planned(t.number, t.params, keep=False)
               for t in ost.get_trials(deepcopy=False)
               if t.number in nums and t.state == TrialState.RUNNING}
        found: dict[str, Outcome] = {}
        for pr in new.values():
            if pr.id in known:  # another trial with the same values
                found[pr.id] = known[pr.id]
            elif pr.id in finished:  # finished before a kill, or an earlier study's
                found[pr.id] = _outcome_of(finished[pr.id], pr, study, runs_dir,
                                           metrics_from_file)
        tasks = make_tasks(list({pr.id: pr for pr in new.values() if pr.id not in found}.values()))
        for task in tasks:
            task.study_record = {**task.study_record, "optimization": record}
        return new, found, tasks

    def register(b: _Batch, prepared: tuple[dict[int, PlannedRun], dict[str, Outcome],
                                            list[RunTask]]) -> list[RunTask]:
        """Add prepared trials to the batch; the tasks still to execute."""
        new, found, tasks = prepared
        b.outcomes.update(found)
        for n, pr in new.items():
            plans[n] = pr
            entries[n] = entry(pr)
            if pr.id in b.outcomes:
                progress.update(b.outcomes[pr.id]["status"] == "ok")
        b.runs.update(new)
        # without the runs that trials before them in the batch made already
        return [t for t in tasks if t.run.id not in b.outcomes]

    def tell_ready(b: _Batch) -> None:
        # In trial order, each trial as soon as its run and those of the trials before it
        # are done, once every trial of the batch is asked (no draw depends on when a
        # tell comes).
        # A run whose file is still being written is told from its early outcome (the
        # same outcome, as the file will hold it): the journal holds that tell, and all
        # that follows it, back until the file is written (``run``).
        order = sorted(b.runs)
        while b.may_tell and b.told < len(order):
            n = order[b.told]
            rid = b.runs[n].id
            out = b.outcomes.get(rid)
            if out is None:
                out = None if b.rewind else b.early.get(rid)
                if out is None:
                    break
                if not b.provisional:
                    journal.hold()
                    b.told_held = b.told
                b.provisional.add(rid)
            trial = b.objs.get(n) or Trial(
                ost, storage.get_trial_id_from_study_id_trial_number(study_id, n))
            if rid not in b.provisional:  # the index never runs ahead of the files
                entries[n] = entry(b.runs[n], out["status"], out["error"], out["metrics"],
                                   out["timings"])
            _tell(ost, opt, trial, b.runs[n], out, TrialState)
            b.told += 1

    def run(b: _Batch, tasks: list[RunTask], draws: _Draws | None = None,
            adopt: Callable[[], list[RunTask]] | None = None) -> int:
        """Execute the tasks; the number executed.

        With an ``early`` executor: each run's outcome comes first early, when its
        metrics are known, then when its file is written. Once every trial of the batch
        is told (those still being written from their early outcomes, under the
        journal's hold), the next batch's first trials are drawn and their tasks made
        (``ahead``) while the last files are written; they start when those are, and
        the journal is written. A run whose file then fails (its worker died, a fault
        of the writer) sets ``b.rewind``: the held tells and the draws ahead are
        forgotten and the batch is told again from what was written (:func:`rewind`).
        ``draws``, not started, is started once the executor has handed the first runs
        over; once they are done, ``adopt()`` gives the batch's later tasks, which join
        this call's queue (a worker free starts one without waiting for the others)."""
        nonlocal started, ahead
        t_exec = t_last = time.perf_counter()
        c_exec = c_last = time.thread_time()
        last = time.monotonic()
        # run id -> when its early outcome came and its handling ended (wall, CPU)
        handled: dict[str, tuple[float, float, float, float]] = {}
        finals = 0
        expected = len(tasks)  # outcomes to come
        queue = deque(tasks) if adopt is not None else tasks
        for out in execute(queue) if tasks else ():
            if draws is not None and draws.ident is None:  # the first runs are handed over
                draws.start()
            if (adopt is not None and draws is not None and not draws.is_alive()
                    and not draws.failed):  # (a fault is raised once the call's runs end)
                more = adopt()
                queue.extend(more)
                expected += len(more)
                adopt = draws = None
            if out is not None and out.get("early"):
                if not announced:
                    continue
                t_e, c_e = time.perf_counter(), time.thread_time()
                b.early[out["id"]] = out
                # the index while a file is written, not between batches where the
                # workers would wait for it; before this run's tell, and not while the
                # journal holds another's back (the record shows Optuna's trials as they
                # are in memory: it never runs ahead of the files)
                if (drawing is None or not drawing.is_alive()) and not journal.held:
                    index()
                tell_ready(b)
                if (ahead is None and width and not b.rewind and b.provisional
                        and b.told == len(b.runs)):
                    ahead = draw_ahead(b)
                    driver["drawn_ahead"] += ahead is not None
                handled[out["id"]] = (t_e, time.perf_counter(), c_e, time.thread_time())
                continue
            if out is not None:
                finals += 1
                t_last, c_last = time.perf_counter(), time.thread_time()
                if finals == expected and out["id"] in handled and out["id"] in b.early:
                    # The call's last run: what was done on its early outcome is time with
                    # no run in flight where it outlasted the file's write (the worker's
                    # own measure of it), as if done after it.
                    t_e, t_d, c_e, c_d = handled[out["id"]]
                    rest_s = (out["timings"].get("total_s", 0.0)
                              - b.early[out["id"]]["timings"].get("run_s", 0.0))
                    excess = min(t_d - t_e, max(0.0, t_d - (t_e + rest_s)))
                    t_last -= excess
                    c_last -= (c_d - c_e) * excess / max(t_d - t_e, 1e-9)
                b.outcomes[out["id"]] = out
                for n, pr in b.runs.items():
                    if pr.id == out["id"]:
                        entries[n] = entry(pr, out["status"], out["error"], out["metrics"],
                                           out["timings"])
                        progress.update(out["status"] == "ok")
                if out["id"] in b.provisional:
                    early = b.early[out["id"]]
                    if _same_outcome(early, out):
                        b.provisional.discard(out["id"])
                    else:
                        b.rewind = True
                    if not b.provisional and not b.rewind:
                        journal.release()  # every told trial's file is written
                tell_ready(b)
            if time.monotonic() - last > 1.0 and (drawing is None or not drawing.is_alive()):
                write_index(study, out_dir, [entries[k] for k in sorted(entries)],
                            list(plans.values()))
                last = time.monotonic()
        driver["execute_s"] += t_last - t_exec
        driver["execute_cpu_s"] += c_last - c_exec
        started = started or bool(tasks)
        return expected

    def draw_ahead(b: _Batch) -> _Ahead | None:
        """The next batch's first trials, one per worker, asked and prepared."""
        numbers = [n for n in range(b.lo + opt.batch, b.lo + 2 * opt.batch) if n < opt.trials]
        if not numbers:
            return None
        head = numbers[:min(width, len(numbers))]
        return _Ahead(head, _ask_batch(ost, opt, head, storage, study_id, Trial), prepare(head))

    def rewind(b: _Batch) -> None:
        """Forget the tells held back and the draws ahead; tell the batch again from
        its outcomes as written (a run whose file failed is a failed trial)."""
        nonlocal ost, storage, ahead
        import optuna
        from optuna.storages import JournalStorage

        journal.rollback()
        storage = JournalStorage(journal)
        ost = optuna.load_study(study_name=name, storage=storage,
                                sampler=_replayable_sampler(opt))
        ahead = None
        b.objs, b.told, b.rewind = {}, b.told_held, False
        b.provisional.clear()
        b.early.clear()
        tell_ready(b)

    t_driver, cpu_driver, main_driver = time.perf_counter(), time.process_time(), time.thread_time()
    clean = False
    # What the imports and the opening made is left out of the collector's passes (two
    # full passes, about 35 ms each, fell between runs early in a study)
    heap = frozen_heap()
    heap.__enter__()
    try:
        while True:
            trials = ost.get_trials(deepcopy=False)
            running = {t.number for t in trials if t.state == TrialState.RUNNING}
            n_done = sum(t.state.is_finished() for t in trials)
            if n_done >= opt.trials and not running:
                break
            lo = (min(running) if running else n_done) // opt.batch * opt.batch
            numbers = [n for n in range(lo, lo + opt.batch) if n < opt.trials or n in running]
            # The first trials of a batch, one per worker, are drawn and started (drawn
            # ahead, while the last files of the batch before were written, where the
            # executor allows); the others are drawn while those run. Not before the
            # executor has run a batch (its worker processes start then, and are forked
            # only when the runner has no other thread; one that replaces a crashed
            # worker runs nothing of Optuna's) unless it says when it has handed its
            # first runs over (the local pool: its workers exist then, and the draws
            # start), nor in a batch resumed after a kill (serially, as it was).
            pre, ahead = ahead, None
            resumed = running - set(pre.numbers if pre is not None else ())
            k = (min(width, len(numbers)) if (started or announced) and width and not resumed
                 else len(numbers))
            head, rest = numbers[:k], numbers[k:]
            if pre is not None and pre.numbers == head:
                b = _Batch(pre.objs, may_tell=not rest, lo=lo)
                new, found, pre_tasks = pre.prepared
                # (drawn before the batch before was known here: a run it made is not
                # made again)
                found.update({t.run.id: known[t.run.id] for t in pre_tasks if t.run.id in known})
                prepared = (new, found, [t for t in pre_tasks if t.run.id not in found])
            else:
                b = _Batch(_ask_batch(ost, opt, head, storage, study_id, Trial),
                           may_tell=not rest, lo=lo)
                prepared = prepare(head)
            journal.flush()  # the trials are in the journal before their runs start
            tasks = register(b, prepared)
            if rest:
                def draw(rest: list[int] = rest, of: tuple = view()) -> tuple:
                    objs = _ask_batch(ost, opt, rest, storage, study_id, Trial)
                    journal.flush()
                    prepared = prepare(rest)
                    index(of=of)
                    return objs, prepared

                def adopt(b: _Batch = b) -> list[RunTask]:
                    """The batch's later trials, drawn: their tasks."""
                    nonlocal drawing
                    objs, prepared = drawing.join()  # (joined below on an interrupt or a fault)
                    drawing = None
                    b.objs.update(objs)
                    b.may_tell = True
                    return register(b, prepared)

                drawing = _Draws(draw, start=not (announced and tasks))
                executed += run(b, tasks, drawing, adopt if announced else None)
                if drawing is not None:  # not adopted while the first runs went on
                    if drawing.ident is None:
                        drawing.start()
                    tasks = adopt()
                else:
                    tasks = []
            executed += run(b, tasks)
            if b.rewind:
                rewind(b)
            known.update(b.outcomes)
            tell_ready(b)
            assert b.told == len(b.runs) and not b.provisional
            # (the tells go to the file with the next batch's first asks, or the index)
            driver["trials"] += len(b.runs)
            if not announced:  # (otherwise written while a file is, see ``run``)
                index()
        clean = True
    finally:
        if drawing is not None:  # an interrupt or a fault while the draws went on
            drawing.join(raise_error=False)
        driver["overhead_s"] = time.perf_counter() - t_driver - driver["execute_s"]
        driver["overhead_cpu_s"] = time.thread_time() - main_driver - driver["execute_cpu_s"]
        driver["cpu_s"] = time.process_time() - cpu_driver
        try:
            journal.flush()  # what was asked and told before a fault or an interrupt
            index(final=clean)
        except OSError:
            if clean:
                raise
        finally:
            heap.__exit__(None, None, None)
    if executed or n_done0 < opt.trials:
        progress.update(True, final=True)
    elif stream is not None:
        stream.write(f"nothing to run: all {opt.trials} trials of {study.name!r} are in "
                     f"{out_dir} (raise optimize.trials to continue the optimisation)\n")
    return StudyOutcome([entries[n] for n in sorted(entries)], executed,
                        time.monotonic() - t_start, out_dir)


@dataclass
class _Batch:
    """A batch of trials on its way: the Trial objects asked here, the planned runs by
    trial number, the outcomes by run id, how many are told, and whether they may be."""

    objs: dict[int, Any]
    may_tell: bool
    lo: int = 0  # its first trial number
    runs: dict[int, PlannedRun] = field(default_factory=dict)
    outcomes: dict[str, Outcome] = field(default_factory=dict)
    told: int = 0
    early: dict[str, Outcome] = field(default_factory=dict)  # outcomes before their files
    provisional: set = field(default_factory=set)  # told early, files not yet written
    told_held: int = 0  # trials told when the journal's hold began
    rewind: bool = False  # a file told early was not written as announced


@dataclass
class _Ahead:
    """The next batch's first trials, drawn while the last files of a batch are written:
    their numbers, the Trial objects, and ``prepare``'s planned runs, outcomes, tasks."""

    numbers: list[int]
    objs: dict[int, Any]
    prepared: tuple


#: How long the background draws let the driver hand the batch's first runs over, when
#: the executor does not say it has (Dask).
_HAND_OFF_S = 0.002


class _Draws(threading.Thread):
    """The draws of a batch's later trials (and their tasks), made in the background
    while its first runs go on; the driver touches nothing of Optuna's until
    :meth:`join` returned.

    Started at once (after :data:`_HAND_OFF_S`), or with ``start=False`` by the driver
    once the executor has handed the first runs over (a new thread and the
    interpreter's lock, which it passes on only every sys.getswitchinterval(), 5 ms,
    would hold the hand-over back)."""

    def __init__(self, draw: Callable[[], Any], start: bool = True) -> None:
        super().__init__(name="taylor-npc-draws", daemon=True)
        self._draw, self._error, self._result = draw, None, None
        self._wait = start
        if start:
            self.start()

    def run(self) -> None:
        if self._wait:
            time.sleep(_HAND_OFF_S)
        try:
            self._result = self._draw()
        except BaseException as exc:  # noqa: BLE001 - raised again by join
            self._error = exc

    @property
    def failed(self) -> bool:
        """The draws ended with an error (which :meth:`join` raises)."""
        return self._error is not None

    def join(self, timeout: float | None = None, raise_error: bool = True) -> Any:
        """Wait for the draws; what the draw returned (its error raised again); None if
        they never started (the executor stopped before handing a run over)."""
        if self.ident is None:
            return None
        super().join(timeout)
        if raise_error and self._error is not None:
            raise self._error
        return self._result


def _ask_batch(ost: Any, opt: Optimization, numbers: Sequence[int], storage: Any,
               study_id: int, Trial: Any) -> dict[int, Any]:
    """Make every trial of the batch RUNNING with all its parameters; returns the Trial
    objects made here, by number."""
    from optuna.trial import TrialState

    objs: dict[int, Any] = {}
    by_number = {t.number: t for t in ost.get_trials(deepcopy=False)}
    for n in numbers:
        t = by_number.get(n)
        if t is not None and t.state == TrialState.RUNNING and set(t.params) != set(opt.parameters):
            # Killed while its parameters were drawn: the rest are drawn as they would
            # have been (each draw is seeded by the trial number and its own name).
            objs[n] = Trial(ost, storage.get_trial_id_from_study_id_trial_number(study_id, n))
            opt.suggest(objs[n])
    while any(n not in by_number or by_number[n].state == TrialState.WAITING for n in numbers):
        trial = ost.ask()
        if trial.number not in numbers:
            raise RuntimeError(f"the optimiser asked trial {trial.number} for the batch "
                               f"{list(numbers)}: the journal is not this runner's")
        opt.suggest(trial)
        objs[trial.number] = trial
        by_number = {t.number: t for t in ost.get_trials(deepcopy=False)}
    return objs


def _outcome_of(rec: Mapping[str, Any], pr: PlannedRun, study: Study, runs_dir: Path,
                metrics_from_file: Callable[[Path, str], dict[str, float]]) -> Outcome:
    """The outcome of a trial's run that is already archived."""
    metrics = rec.get("metrics")
    if metrics is None or rec.get("metric_specs") != canonical_json(study.metrics):
        metrics = metrics_from_file(runs_dir / f"{pr.id}.mcap", rec["status"])
    return {"id": pr.id, "status": rec["status"], "error": rec.get("error", ""),
            "metrics": dict(metrics), "timings": dict(rec.get("timings") or {}),
            "file": f"{pr.id}.mcap"}


def _tell(ost: Any, opt: Optimization, trial: Any, pr: PlannedRun, out: Outcome,
          TrialState: Any) -> None:
    """Tell one trial its run's result: the objectives, or FAIL with the reason."""
    metrics = {k: float(v) for k, v in out["metrics"].items()}
    status, error = out["status"], out["error"]
    values = [metrics.get(m, math.nan) for m, _ in opt.objectives]
    if status == "ok" and any(math.isnan(v) for v in values):
        bad = [m for (m, _), v in zip(opt.objectives, values) if math.isnan(v)]
        error = f"objective {', '.join(bad)} is NaN (no sample in its window?)"
    # One journal entry for all of it (optuna-dashboard shows it among the user attributes).
    # the timings its run file holds: those measured after the write (write_s, total_s)
    # are not known when a trial is told early, and go to the index only
    timings = {k: v for k, v in (out.get("timings") or {}).items() if k not in AFTER_WRITE}
    trial.set_user_attr("run", {"id": pr.id, "status": status, "error": error,
                                "metrics": jsonable(metrics), "timings": jsonable(timings)})
    if status != "ok" or error:
        ost.tell(trial, state=TrialState.FAIL)
        return
    given = trial.constraints  # already set when a kill came between this and the tell
    for c in opt.constraints:
        if c.text not in given:
            trial.set_constraint(c.text, c.violation(metrics))
    ost.tell(trial, values)


def _same_outcome(early: Outcome, final: Outcome) -> bool:
    """Whether a run's file holds the outcome its early announcement gave."""
    return (early["status"], early["error"], repr(sorted(early["metrics"].items()))) == \
        (final["status"], final["error"], repr(sorted(final["metrics"].items())))


def _decode(d: Mapping[str, Any]) -> dict[str, float]:
    return {k: float(v) if v is not None else math.nan for k, v in d.items()}


# --- the record ---------------------------------------------------------------------------


def _dominates(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(x <= y for x, y in zip(a, b)) and any(x < y for x, y in zip(a, b))


def best_trials(trials: Sequence[Mapping[str, Any]], directions: Sequence[str]) -> list[int]:
    """Numbers of the best feasible trials: the single best (lowest number on a tie) for
    one objective, the Pareto front (non-dominated feasible trials) for several.

    Parameters
    ----------
    trials : list of dict
        With ``number``, ``feasible``, ``values`` (one per objective) and ``run_id``;
        trials of one run (the same values drawn twice) count once, as the first.
    directions : list of str
        ``minimize`` or ``maximize`` per objective.
    """
    sign = [1.0 if d == "minimize" else -1.0 for d in directions]
    first: dict[Any, Mapping[str, Any]] = {}
    for t in sorted(trials, key=lambda t: t["number"]):
        first.setdefault(t.get("run_id") or t["number"], t)
    ok = [(t["number"], [s * v for s, v in zip(sign, t["values"])]) for t in first.values()
          if t["feasible"]]
    if not ok:
        return []
    if len(directions) == 1:
        return [min(ok, key=lambda x: (x[1][0], x[0]))[0]]
    return sorted(n for n, v in ok if not any(_dominates(w, v) for _, w in ok))


def _record(ost: Any, opt: Optimization, study: Study, entries: Mapping[int, Mapping[str, Any]],
            driver: Mapping[str, float], final: bool) -> dict[str, Any]:
    from optuna.trial import TrialState

    rows = []
    for t in ost.get_trials(deepcopy=False):
        e = entries.get(t.number)
        metrics = dict(e["metrics"]) if e else {}
        complete = t.state == TrialState.COMPLETE
        violations = {c.text: c.violation(metrics) for c in opt.constraints}
        rows.append({
            "number": t.number, "state": t.state.name, "params": t.params,
            "values": list(t.values) if complete else None,
            "run_id": t.user_attrs.get("run", {}).get("id", e["id"] if e else None),
            "file": e["file"] if e else None, "status": e["status"] if e else "pending",
            "error": t.user_attrs.get("run", {}).get("error", ""), "metrics": metrics,
            "violations": violations,
            "feasible": bool(complete and all(v <= 0 for v in violations.values())),
            "baseline": t.user_attrs.get("baseline"),
        })
    best = best_trials([r for r in rows if r["values"] is not None], opt.directions)
    importances = _importances(ost, opt) if final else {}
    import optuna

    return {"study": study.name, "optuna_study": ost.study_name, "storage": JOURNAL,
            "optuna": optuna.__version__, "sampler": opt.sampler,
            "sampler_options": opt.sampler_options, "seed": opt.seed, "batch": opt.batch,
            "trials_requested": opt.trials, "parameters": opt.parameters,
            "objectives": [{"metric": m, "direction": d} for m, d in opt.objectives],
            "constraints": [{"text": c.text, "metric": c.metric, "op": c.op, "limit": c.limit}
                            for c in opt.constraints],
            "baselines": {r["baseline"]: r["number"] for r in rows if r["baseline"]},
            "best": best, "importances": importances, "complete": final,
            "driver": dict(driver), "trials": rows}


def _importances(ost: Any, opt: Optimization) -> dict[str, dict[str, float]]:
    """PED-ANOVA importance of each parameter for each objective, over the feasible
    complete trials (Optuna's default evaluator; empty when it cannot tell)."""
    import optuna
    from optuna.trial import TrialState

    out: dict[str, dict[str, float]] = {}
    varied = [n for n, s in opt.parameters.items()]
    for i, (metric, _) in enumerate(opt.objectives):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                imp = optuna.importance.get_param_importances(
                    ost, params=varied, target=lambda t, i=i: t.values[i])
        except (ValueError, RuntimeError, ZeroDivisionError):
            continue
        if imp and all(math.isfinite(v) for v in imp.values()):
            out[metric] = {k: float(v) for k, v in imp.items()}
    done = [t for t in ost.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    return out if len(done) >= 2 else {}


def read_record(out_dir: str | Path) -> dict[str, Any] | None:
    """``optimization.json`` of a study folder, or None when it is not an optimisation."""
    p = Path(out_dir) / RECORD
    if not p.is_file():
        return None
    return json.loads(p.read_text(encoding="utf-8"))


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def summary_lines(out_dir: str | Path) -> list[str]:
    """What ``taylor-npc run`` prints after an optimisation's table: the best trial (or
    the Pareto front) and each baseline, with the constraints."""
    rec = read_record(out_dir)
    if rec is None:
        return []
    by = {t["number"]: t for t in rec["trials"]}
    objectives = [o["metric"] for o in rec["objectives"]]
    cons = [c["metric"] for c in rec["constraints"]]

    def describe(t: Mapping[str, Any]) -> str:
        params = ", ".join(f"{k} = {_fmt(v)}" for k, v in t["params"].items())
        mets = ", ".join(f"{m} = {_fmt(t['metrics'].get(m, math.nan))}"
                         for m in dict.fromkeys(objectives + cons))
        return f"trial {t['number']} (run {str(t['run_id'])[:10]}): {params}; {mets}"

    n_feasible = sum(t["feasible"] for t in rec["trials"])
    lines = [f"optimisation {rec['optuna_study']} ({rec['sampler']}, seed {rec['seed']}, "
             f"batch {rec['batch']}): {len(rec['trials'])} trials, {n_feasible} feasible"
             + (f" under {'; '.join(c['text'] for c in rec['constraints'])}"
                if rec["constraints"] else "")]
    if not rec["best"]:
        lines.append("no feasible trial yet")
    elif len(objectives) == 1:
        lines.append("best " + describe(by[rec["best"][0]]))
    else:
        lines.append(f"Pareto front: {len(rec['best'])} trials ({', '.join(map(str, rec['best']))})")
    for bname, n in rec["baselines"].items():
        if n in by:
            lines.append(f"baseline {bname}: " + describe(by[n]))
    lines.append(f"optimiser state: {Path(out_dir) / JOURNAL} (optuna-dashboard reads it)")
    return lines
