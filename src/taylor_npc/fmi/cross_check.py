"""FMI Cross-Check packages of the product's FMUs, written and checked by fmpy's own code.

The FMI Cross-Check (https://github.com/modelica/fmi-cross-check, rules 4.1) is how an
exporting tool shows that its FMUs run elsewhere: for each FMU a folder
``fmus/2.0/cs/<platform>/taylor-npc/<version>/<Model>/`` with

``<Model>.fmu``
    the FMU;
``<Model>_in.csv``
    the input trajectories, when the FMU has inputs (linear interpolation between rows);
``<Model>_ref.csv``
    the reference result as computed by the exporting tool (at most 10 outputs);
``<Model>_ref.opt``
    ``StartTime``, ``StopTime``, ``StepSize``, ``RelTol``;
``ReadMe.md``
    what the model is, where the inputs and the reference come from, how to rerun.

**Inputs.** The controllers and plants are fed the signals of a real closed loop: the
core simulator (:func:`taylor_npc.control.simulate.simulate`, no FMI) on the preset whose
settings are the FMUs' defaults (``arm-nominal-printed``, ``unicycle``), over
:data:`STOP_TIME`. An importer simulates with the FMU's default start values and these
inputs, so every package is self-contained.

**Reference.** The Python twin of the FMU (its pythonfmu adapter class, instantiated
in-process, no FMI binary between) driven through the ``Fmi2Slave`` API with exactly
the call sequence of fmpy's importer (``fmpy.simulate_fmu`` in co-simulation): inputs
set at ``t_k``, ``doStep(t_k, t_{k+1} - t_k)``, outputs read at ``t_{k+1}``, on the
communication grid that ``fmpy.simulate_fmu`` derives from the model description. For
a native FMU the cross-check therefore also checks it against its Python twin.

**Checking.** :func:`check` runs ``fmpy.cross_check.validate_vendor_repo`` on the
tree: ``validate_test_fmu`` on every FMU folder (model description, the 10 MB / 1 MB
size rules, the ``.opt`` and CSV files) and, for every result that fmpy produced by
simulating an FMU back with the importer's call (``fmpy.simulate_fmu(validate=False,
step_size=..., stop_time=..., input=..., output=...)``, as
``python -m fmpy.cross_check --simulate`` does), ``validate_cross_check_result``:
the result within fmpy's epsilon band of the reference. It also reports the largest
deviation from the reference, which for these FMUs is far inside that band.
"""
from __future__ import annotations

import dataclasses
import importlib
import math
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

import taylor_npc
from ..control.errors import TaylorNPCError

__all__ = ["STOP_TIME", "LOOPS", "Package", "loop_signals", "importer_grid",
           "python_reference", "write_package", "generate", "simulate_back", "check",
           "collect_fmus", "build_default", "loop_samples"]

#: Length of every cross-check run [s]: with the FMUs' 1 ms default step this is 1000
#: communication steps, the most fmpy's importer takes before it doubles its interval.
STOP_TIME = 1.0

#: The closed loops whose signals feed the FMUs' inputs: core preset per plant.
LOOPS = {"arm": "arm-nominal-printed", "unicycle": "unicycle"}

#: Largest number of reference signals (rules 4.1, 9.1.4: "at most 10").
MAX_REFERENCE_SIGNALS = 10

TOOL = "taylor-npc"
PYTHON_SUFFIX = "_py"  # package name of a pythonfmu twin beside its native FMU
REPO_ROOT = Path(__file__).resolve().parents[3]


class CrossCheckError(TaylorNPCError):
    """A package that cannot be written; the message names the FMU and the variable."""


# ------------------------------------------------------------------------- inputs
def loop_signals(kind: str, stop_time: float = STOP_TIME) -> Dict[str, np.ndarray]:
    """The signals of the closed loop ``kind``, by FMU variable name.

    Parameters
    ----------
    kind : {"arm", "unicycle"}
        Which loop of :data:`LOOPS`.
    stop_time : float
        Simulated duration [s].

    Returns
    -------
    dict
        ``"time"`` and one array per FMU input name the loop provides (the plant's
        outputs, the reference's outputs and the controller's outputs at ``t_k``).
    """
    from ..control.presets import get as preset
    from ..control.simulate import simulate

    res = simulate(dataclasses.replace(preset(LOOPS[kind]), t_final=stop_time))
    if res.error:
        raise CrossCheckError(f"loop {LOOPS[kind]}: {res.error}")
    s = res.signals
    if kind == "arm":
        columns = {"q1": s["q"][:, 0], "q2": s["q"][:, 1],
                   "q_dot1": s["q_dot"][:, 0], "q_dot2": s["q_dot"][:, 1],
                   "tau1": s["tau"][:, 0], "tau2": s["tau"][:, 1]}
        for name in ("q_ref", "q_dot_ref", "q_ddot_ref"):
            columns[f"{name}1"], columns[f"{name}2"] = s[name][:, 0], s[name][:, 1]
    else:
        columns = {}
        for i, axis in enumerate(("x", "y", "theta")):
            columns[axis] = s["Z"][:, i]
            columns[f"{axis}_ref"] = s["Z_ref"][:, i]
            columns[f"{axis}_dot_ref"] = s["Z_ref_dot"][:, i]
        columns["v"], columns["w"] = s["U"][:, 0], s["U"][:, 1]
    return {"time": res.t, **columns}


def importer_grid(model_description, start_time: float, stop_time: float) -> np.ndarray:
    """The communication points ``fmpy.simulate_fmu`` uses for a co-simulation FMU.

    fmpy (0.3.x) ignores ``step_size`` in co-simulation: it steps at the output
    interval, taken from ``fixedInternalStepSize`` or the default experiment's
    ``stepSize`` and doubled while the run would have more than 1000 intervals, and
    computes the points as ``start + (n + 1) * interval`` up to the stop time.

    Returns
    -------
    numpy.ndarray
        ``t_0 = start_time, t_1, ..., t_N`` (the last one is the stop time, or within
        fmpy's ``isclose`` of it).
    """
    from fmpy.simulation import auto_interval
    from math import isclose  # as fmpy.simulation uses it

    cs = model_description.coSimulation
    experiment = model_description.defaultExperiment
    interval = None
    if cs.fixedInternalStepSize is not None:
        interval = float(cs.fixedInternalStepSize)
    elif experiment is not None and experiment.stepSize is not None:
        interval = float(experiment.stepSize)
    if interval is not None:
        while (stop_time - start_time) / interval > 1000:
            interval *= 2
    else:
        interval = auto_interval(stop_time - start_time)
    times = [start_time]
    n = 0
    while not (times[-1] > stop_time or isclose(times[-1], stop_time)):
        point = start_time + (n + 1) * interval
        if point > stop_time and not isclose(point, stop_time):
            break  # fmpy stops here when the FMU cannot shorten a step (ours cannot)
        times.append(point)
        n += 1
    return np.array(times)


# ---------------------------------------------------------------------- reference
def _adapters() -> Dict[str, Path]:
    """Model identifier -> pythonfmu adapter script (the build's own table)."""
    from .build import ADAPTERS

    return dict(ADAPTERS)


def python_twin(model: str):
    """The pythonfmu ``Fmi2Slave`` class of ``model``, imported from its adapter."""
    adapters = _adapters()
    if model not in adapters:
        raise CrossCheckError(f"{model}: no Python twin (known: {', '.join(adapters)})")
    script = adapters[model]
    for folder in (script.parent, REPO_ROOT / "fmu_src"):
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
    return getattr(importlib.import_module(script.stem), model)


def python_reference(model: str, times: np.ndarray, inputs: Dict[str, np.ndarray],
                     outputs: Sequence[str]) -> Dict[str, np.ndarray]:
    """Outputs of the Python twin of ``model`` driven as fmpy's importer drives an FMU.

    Parameters
    ----------
    model : str
        Model identifier.
    times : numpy.ndarray
        Communication points (see :func:`importer_grid`).
    inputs : dict
        Input name -> value at each point of ``times``.
    outputs : sequence of str
        Output names to record.

    Returns
    -------
    dict
        ``"time"`` and each output at each point.

    Raises
    ------
    CrossCheckError
        If the twin logs an error or discards a step.
    """
    from pythonfmu.enums import Fmi2Status

    slave = python_twin(model)(instance_name=f"{model}-reference")
    vr = {var.name: ref for ref, var in slave.vars.items()}
    in_vrs = [vr[name] for name in inputs]
    in_rows = np.column_stack([inputs[name] for name in inputs]) if inputs else None
    out_vrs = [vr[name] for name in outputs]
    rows = np.empty((len(times), len(out_vrs)))

    def errors() -> List[str]:
        return [m.msg for m in slave.log_queue if m.status >= Fmi2Status.error]

    def set_inputs(k: int) -> None:
        if in_vrs:
            slave.set_real(in_vrs, [float(v) for v in in_rows[k]])

    slave.setup_experiment(float(times[0]), float(times[-1]), None)
    slave.enter_initialization_mode()
    set_inputs(0)
    slave.exit_initialization_mode()
    rows[0] = slave.get_real(out_vrs)
    for k in range(len(times) - 1):
        set_inputs(k)
        if not slave.do_step(float(times[k]), float(times[k + 1] - times[k])):
            raise CrossCheckError(f"{model}: the Python twin discarded the step at "
                                  f"t = {times[k]!r}: {'; '.join(errors())}")
        rows[k + 1] = slave.get_real(out_vrs)
    if errors():
        raise CrossCheckError(f"{model}: the Python twin logged: {'; '.join(errors())}")
    if not np.all(np.isfinite(rows)):
        raise CrossCheckError(f"{model}: the reference is not finite")
    return {"time": times, **{name: rows[:, i] for i, name in enumerate(outputs)}}


# ------------------------------------------------------------------------- files
def _write_csv(path: Path, columns: Dict[str, np.ndarray]) -> None:
    """CSV as the rules' appendix B wants it: quoted names, C float literals, 17 digits."""
    names = list(columns)
    table = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in table:
            f.write(",".join(format(v, ".17g") for v in row) + "\n")


def _kind(fmu: Path) -> str:
    """``"native"`` (C sources), ``"light"`` or ``"bundled"`` (pythonfmu FMUs, as their
    ``resources/npc_fmu/runtime.cfg`` says), ``"python"`` (a stock pythonfmu FMU)."""
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        if "resources/npc_fmu/runtime.cfg" in names:
            cfg = zf.read("resources/npc_fmu/runtime.cfg").decode("utf-8", "replace")
            mode = next((line.split("=", 1)[1].strip() for line in cfg.splitlines()
                         if line.startswith("mode=")), "")
            return mode if mode in ("light", "bundled") else "python"
    if "resources/slavemodule.txt" in names:
        return "python"
    if any(n.startswith("sources/") and n.endswith(".c") for n in names):
        return "native"
    raise CrossCheckError(f"{fmu}: neither a pythonfmu FMU nor a native FMU with sources")


def _without_binaries(fmu: Path, target: Path) -> None:
    """Copy ``fmu`` to ``target`` without its ``binaries/``: the c-code FMU."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                dst.writestr(info, src.read(info))


def _platforms(fmu: Path, kind: str) -> List[str]:
    """Cross-check platforms an FMU serves: its binaries, and c-code for sources."""
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    platforms = [p for p in ("linux64", "win64", "darwin64")
                 if any(n.startswith(f"binaries/{p}/") for n in names)]
    if kind == "native" and any(n.startswith("sources/") for n in names):
        platforms.append("c-code")
    return platforms


@dataclass(frozen=True)
class Package:
    """One written cross-check folder.

    Attributes
    ----------
    model : str
        Model identifier (the FMU's).
    name : str
        Folder and file name: the model identifier, plus ``_py`` for a Python twin.
    platform : str
        Cross-check platform of the folder.
    kind : str
        ``"native"`` or ``"python"``.
    path : pathlib.Path
        The folder.
    """

    model: str
    name: str
    platform: str
    kind: str
    path: Path


_README = """# {name}: {model} of taylor-npc {version} ({kind_text}), {platform}

{description}

- FMI 2.0 co-simulation, model identifier `{model}`, GUID `{guid}`.
- {kind_detail}
- Inputs (`{name}_in.csv`): {inputs_text}
- Reference (`{name}_ref.csv`): {outputs_text}, from t = {start:g} s to {stop:g} s at
  {step:g} s, computed by the Python twin of this FMU (its pythonfmu adapter
  in-process, no FMI binary) with the call sequence of fmpy's importer: inputs set at
  t_k, doStep(t_k, t_(k+1) - t_k), outputs read at t_(k+1). Default start values
  throughout.
- Regenerate: `taylor-npc cross-check --out DIR` (module
  `taylor_npc.fmi.cross_check`); the equations are in `docs/derivation.md` of the
  taylor-npc repository, with the paper's equation numbers.
"""


def write_package(fmu: Path, out: Path, signals: Dict[str, Dict[str, np.ndarray]],
                  version: str = taylor_npc.__version__,
                  stop_time: float = STOP_TIME) -> List[Package]:
    """Write the cross-check folders of one FMU (one per platform it serves).

    Parameters
    ----------
    fmu : pathlib.Path
        A product FMU (native or pythonfmu).
    out : pathlib.Path
        Root of the vendor tree (``fmus/`` is created in it).
    signals : dict
        Loop kind -> :func:`loop_signals` of it (computed once for all FMUs).
    version : str
        Tool version in the path.
    stop_time : float
        ``StopTime`` of the run.

    Returns
    -------
    list of Package

    Raises
    ------
    CrossCheckError
        If an input has no loop signal, or the twin fails.
    """
    from fmpy import read_model_description

    try:
        md = read_model_description(str(fmu))
    except Exception as exc:  # a broken zip or XML: one line, not a traceback
        raise CrossCheckError(f"{fmu}: cannot read the FMU: {exc}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise CrossCheckError(f"{fmu}: not an FMI 2.0 co-simulation FMU")
    model = md.coSimulation.modelIdentifier
    kind = _kind(fmu)
    name = model if kind == "native" else model + PYTHON_SUFFIX
    in_names = [v.name for v in md.modelVariables if v.causality == "input"]
    out_names = [v.name for v in md.modelVariables
                 if v.causality == "output"][:MAX_REFERENCE_SIGNALS]
    if not out_names:
        raise CrossCheckError(f"{fmu}: no outputs to compare")
    start = 0.0
    times = importer_grid(md, start, stop_time)
    if len(times) < 2:
        raise CrossCheckError(f"{fmu}: stop time {stop_time:g} s is shorter than one "
                              "communication step of the importer")
    step = float(times[1] - times[0])

    inputs: Dict[str, np.ndarray] = {}
    if in_names:
        loop = next((k for k, cols in signals.items() if all(n in cols for n in in_names)),
                    None)
        if loop is None:
            missing = [n for n in in_names if not any(n in c for c in signals.values())]
            raise CrossCheckError(f"{fmu}: input {missing[0] if missing else in_names[0]} "
                                  f"has no signal in the loops {', '.join(LOOPS.values())}")
        cols = signals[loop]
        inputs = {n: np.interp(times, cols["time"], cols[n]) for n in in_names}
    reference = python_reference(model, times, inputs, out_names)

    if kind == "native":
        kind_text = "native C FMU"
        kind_detail = ("Native: C99 sources in `sources/` (listed in the model description), "
                       "no dependency; binaries for the platforms in `binaries/`.")
    elif kind == "bundled":
        kind_text = "pythonfmu FMU, self-contained"
        kind_detail = ("Self-contained pythonfmu FMU: it carries libpython and the modules "
                       "it imports in `binaries/` and `resources/`.")
    else:
        kind_text = "pythonfmu FMU, light variant"
        kind_detail = ("Light pythonfmu FMU: it runs on the Python that built it and that "
                       "Python's site-packages (numpy), so only on a machine with that "
                       "interpreter at the same path (`resources/npc_fmu/runtime.cfg` "
                       "records it); use the native FMU elsewhere.")
    packages = []
    for platform in _platforms(fmu, kind):
        folder = out / "fmus" / "2.0" / "cs" / platform / TOOL / version / name
        folder.mkdir(parents=True, exist_ok=True)
        if platform == "c-code":  # sources only: an importer compiles them
            _without_binaries(fmu, folder / f"{name}.fmu")
        else:
            shutil.copyfile(fmu, folder / f"{name}.fmu")
        if inputs:
            _write_csv(folder / f"{name}_in.csv", {"time": times, **inputs})
        _write_csv(folder / f"{name}_ref.csv", reference)
        (folder / f"{name}_ref.opt").write_text(
            f"StartTime, {start!r}\nStopTime, {stop_time!r}\nStepSize, {step!r}\n"
            f"RelTol, 1e-08\n", encoding="utf-8")
        loop_text = (f"the closed loop of the core preset `{LOOPS[loop]}` (core simulator, "
                     f"no FMI)" if in_names else "")
        (folder / "ReadMe.md").write_text(_README.format(
            name=name, model=model, version=version, kind_text=kind_text, platform=platform,
            description=md.description or "", guid=md.guid, kind_detail=kind_detail,
            inputs_text=(f"{', '.join(in_names)} from {loop_text}, one row per "
                         f"communication point" if in_names else "none (no inputs)"),
            outputs_text=", ".join(out_names), start=start, stop=stop_time, step=step),
            encoding="utf-8")
        packages.append(Package(model, name, platform, kind, folder))
    return packages


def loop_samples(stop_time: float) -> float:
    """Samples the core simulator computes for the loops of :data:`LOOPS` over
    ``stop_time`` (the most of any loop): what :func:`generate` allocates, known before."""
    from ..control.presets import get as preset

    return max(stop_time / preset(name).Ts for name in LOOPS.values())


def generate(fmus: Sequence[Path], out: Path, stop_time: float = STOP_TIME,
             progress: Optional[Callable[[Path, List[Package]], None]] = None) -> List[Package]:
    """Write the cross-check folders of every FMU in ``fmus`` under ``out``.

    ``progress(fmu, packages)`` is called after each FMU with the folders written for it.
    """
    signals = {kind: loop_signals(kind, stop_time) for kind in LOOPS}
    packages: List[Package] = []
    for fmu in fmus:
        written = write_package(Path(fmu), Path(out), signals, stop_time=stop_time)
        packages += written
        if progress is not None:
            progress(Path(fmu), written)
    return packages


# ---------------------------------------------------------------------- checking
def _read_csv(path: Path):
    from fmpy.cross_check.validate_vendor_repo import read_csv

    return read_csv(str(path))


def _compile_c_code(fmu: Path, workdir: Path) -> Path:
    """Extract a source-only FMU and build its binary with fmpy's own build.

    ``fmpy.build.build_platform_binary`` (CMake with fmpy's ``CMakeLists.txt``, the
    importer's "compile the sources" path) writes ``binaries/<this platform>/`` into
    the extracted folder, which ``fmpy.simulate_fmu`` then accepts as the FMU.
    """
    unzipped = workdir / fmu.stem
    shutil.rmtree(unzipped, ignore_errors=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    build_dir = workdir / f"{fmu.stem}.cmake"
    build_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from fmpy.build import build_platform_binary; "
                               "build_platform_binary(sys.argv[1], build_dir=sys.argv[2])",
         str(unzipped), str(build_dir)],
        capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise CrossCheckError(f"{fmu}: fmpy's build of the sources failed: "
                              f"{(proc.stderr or proc.stdout).strip()[-2000:]}")
    return unzipped


def simulate_back(package: Package, workdir: Optional[Path] = None):
    """Simulate a package's FMU with fmpy as its cross-check importer does.

    The call is the one of ``python -m fmpy.cross_check --simulate``
    (``fmpy/cross_check/__main__.py``), which cannot be imported (it parses the
    command line at import). A ``c-code`` package is first compiled from its sources
    by fmpy's own build (:func:`_compile_c_code`, into ``workdir``).

    Returns
    -------
    numpy.ndarray
        fmpy's structured result.
    """
    import fmpy
    from fmpy.util import read_ref_opt_file

    folder, name = package.path, package.name
    opts = read_ref_opt_file(str(folder / f"{name}_ref.opt"))
    in_csv = folder / f"{name}_in.csv"
    reference = _read_csv(folder / f"{name}_ref.csv")
    filename = str(folder / f"{name}.fmu")
    if package.platform == "c-code":
        filename = str(_compile_c_code(folder / f"{name}.fmu", Path(workdir)))
    return fmpy.simulate_fmu(
        filename=filename, validate=False,
        step_size=None if opts["StepSize"] == 0 else opts["StepSize"],
        stop_time=opts["StopTime"],
        input=fmpy.util.read_csv(str(in_csv)) if in_csv.is_file() else None,
        output=list(reference.dtype.names[1:]))


def max_deviation(result, reference) -> float:
    """Largest ``|y - y_ref|`` over every signal, relative to ``max(1, max |y_ref|)``.

    Both arrays must be on the same time grid (fmpy's result and our reference are).
    """
    t, t_ref = result[result.dtype.names[0]], reference[reference.dtype.names[0]]
    if len(t) != len(t_ref) or not np.allclose(t, t_ref, rtol=0, atol=1e-12):
        return math.inf
    worst = 0.0
    for name in reference.dtype.names[1:]:
        y_ref = reference[name]
        scale = max(1.0, float(np.max(np.abs(y_ref))))
        worst = max(worst, float(np.max(np.abs(result[name] - y_ref))) / scale)
    return worst


@dataclass
class CheckReport:
    """What :func:`check` found.

    Attributes
    ----------
    problems : list of str
        ``fmpy.cross_check.validate_vendor_repo.validate_repo``'s problems, then any FMU
        fmpy could not simulate back. Empty when everything passed.
    fmu_count, result_count : int
        FMU folders and importer results fmpy validated.
    deviation : dict
        Package folder -> :func:`max_deviation` of fmpy's result from the reference.
    """

    problems: List[str]
    fmu_count: int
    result_count: int
    deviation: Dict[str, float]


def check(out: Path, packages: Sequence[Package],
          progress: Optional[Callable[[Package], None]] = None) -> CheckReport:
    """Simulate every package of this platform back with fmpy and validate the tree.

    fmpy's results go to ``results/2.0/cs/<platform>/FMPy/<fmpy version>/taylor-npc/
    <version>/<Model>/`` with ``<Model>_out.csv`` and ``passed`` (fmpy's band check,
    ``fmpy.cross_check.validate_result``, found nothing) or ``failed``; then
    ``validate_repo`` checks the FMU folders and every ``passed`` result against its
    reference. A ``c-code`` FMU is compiled by fmpy's build first; FMUs of another
    platform (win64 on Linux) are validated, not simulated. ``progress(package)`` is
    called after each package simulated back.
    """
    import fmpy
    from fmpy import platform as host_platform
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import validate_repo
    from fmpy.util import read_ref_opt_file

    out = Path(out)
    problems: List[str] = []
    deviation: Dict[str, float] = {}
    work = tempfile.TemporaryDirectory(prefix="npc_xc_build_")
    for package in packages:
        if package.platform not in (host_platform, "c-code"):
            continue
        folder, name = package.path, package.name
        try:
            result = simulate_back(package, Path(work.name))
        except Exception as exc:  # fmpy raises plain Exceptions
            problems.append(f"{folder}: fmpy could not simulate {name}.fmu: {exc}")
            if progress is not None:
                progress(package)
            continue
        reference = _read_csv(folder / f"{name}_ref.csv")
        opts = read_ref_opt_file(str(folder / f"{name}_ref.opt"))
        problem = validate_result(result=result, reference=reference,
                                  t_start=opts["StartTime"], t_stop=opts["StopTime"])
        deviation[str(folder)] = max_deviation(result, reference)
        version = folder.parent.name
        res_dir = (out / "results" / "2.0" / "cs" / package.platform / "FMPy" /
                   fmpy.__version__ / TOOL / version / name)
        res_dir.mkdir(parents=True, exist_ok=True)
        for old in ("passed", "failed"):
            (res_dir / old).unlink(missing_ok=True)
        _write_csv(res_dir / f"{name}_out.csv",
                   {n: result[n] for n in result.dtype.names})
        (res_dir / ("passed" if problem is None else "failed")).touch()
        if problem is not None:
            problems.append(f"{res_dir}: {problem}")
        if progress is not None:
            progress(package)
    work.cleanup()
    fmu_count, result_count, repo_problems = validate_repo(str(out))
    return CheckReport(repo_problems + problems, fmu_count, result_count, deviation)


def simulated_here(packages: Sequence[Package]) -> List[Package]:
    """The packages :func:`check` simulates on this machine (this platform, c-code)."""
    from fmpy import platform as host_platform

    return [p for p in packages if p.platform in (host_platform, "c-code")]


def collect_fmus(paths: Sequence[Path]) -> List[Path]:
    """The FMU files named by ``paths`` (files, or folders of ``*.fmu``).

    Raises
    ------
    FileNotFoundError
        With one line naming a path that is neither, or when no FMU is found.
    """
    fmus: List[Path] = []
    for path in paths:
        path = Path(path)
        if path.is_dir():
            fmus += sorted(path.glob("*.fmu"))
        elif path.suffix == ".fmu" and path.is_file():
            fmus.append(path)
        else:
            raise FileNotFoundError(f"{path}: not an FMU or a folder of FMUs")
    if not fmus:
        raise FileNotFoundError(f"no FMU in {', '.join(map(str, paths))}")
    return fmus


def build_default(dest: Path) -> List[Path]:
    """The light pythonfmu FMUs (``--light``: the self-contained ones exceed the
    cross-check's 10 MB) and the native FMUs (win64 too where mingw-w64 is)."""
    import importlib.util

    from .build import ADAPTERS, build_all

    names = [n for n in ADAPTERS if n != "NmpcController" or importlib.util.find_spec("casadi")]
    return (build_all(dest / "python", names, light=True) +
            build_all(dest / "native", native=True))
