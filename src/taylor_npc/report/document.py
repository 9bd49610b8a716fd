"""``taylor-npc report DIR``: figures and a summary of archived studies.

Reads only the archive: the study index (``manifest.json``) of each study folder and the
runs' MCAP files, never a simulator. ``DIR`` is one study's output folder
(``taylor-npc run STUDY.yaml --out DIR``) or a folder holding several of them; the runs
of all of them are pooled for the paper's figures. Written into ``DIR``:

``report.md``
    The paper's figures that the archive has runs for (with the runs used), the preset
    comparisons, and per study its description, summary table and sweep plots.
``fig1_unicycle_path.png`` ... ``fig8_mismatch.png``
    The paper's Figs. 1-8 (Section 3), each from the runs whose parameters are the
    paper's (:data:`PAPER_RUNS`).
``compare_arm_weights.png``, ``compare_integral_coefficients.png``
    Printed weights against tight R; exact against printed alpha_k of eq. (23).
``sweep_<study>_<parameter>.png``, ``heatmap_<study>.png``
    Every metric against every swept parameter (:mod:`taylor_npc.report.sweeps`).
``foxglove_layout_<arm|unicycle>.json``
    Foxglove layouts with the same plots for any run file of that loop.
"""

from __future__ import annotations

import functools
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..archive import runs as archive
from ..common.files import file_kind, read_regular
from ..common.records import unjson_float
from .needs import ARM, MISMATCH, PAPER_RUNS, PRINTED, STOP_MISMATCH, UNICYCLE
from .select import TWINS_KEY, SelectionError, describe, select_all, select_one, twins_value
from ..common.wording import plural
from .signals import LEGACY_PARAMETERS, UNITS, canonical_parameters, kind_of, plot_signals

__all__ = ["StudyIndex", "load_index", "study_dirs", "build_report", "report_steps",
           "PAPER_RUNS", "format_value"]

REPORT = "report.md"
_OWNED = ("fig[1-8]_*.png", "compare_*.png", "claims_*.png", "sweep_*.png", "heatmap_*.png", "scatter_*.png",
          "foxglove_layout_*.json")

#: Values the paper prints (Section 3), marked in the sweep plots, by loop.
PAPER_VALUES: dict[str, dict[str, float]] = {
    "arm": {**ARM, **PRINTED, **MISMATCH, "controller.observer": 1.0, "controller.Q0_11": 1e4,
            "controller.Q0_22": 1e4},
    "unicycle": UNICYCLE,
}


# --- the index ----------------------------------------------------------------------------


@dataclass
class StudyIndex:
    """One study folder: its index and the complete parameters of each finished run.

    Attributes
    ----------
    dir : Path
    manifest : dict
        ``manifest.json`` with metric, parameter and timing values decoded.
    parameters : dict of str to dict
        Run id -> every parameter value of the run (from its MCAP ``run`` record), under
        the systems' names (:func:`~taylor_npc.report.signals.canonical_parameters`),
        with ``system.fmus`` filled in from what ran (:mod:`~taylor_npc.report.select`).
    fmu_hashes : dict of str to dict
        Run id -> SHA-256 of each FMU it loaded, by instance (its ``provenance``).
    """

    dir: Path
    manifest: dict[str, Any]
    parameters: dict[str, dict[str, float]] = field(default_factory=dict)
    root: Path | None = None
    fmu_hashes: dict[str, dict[str, str]] = field(default_factory=dict)

    def link(self, run: Mapping[str, Any]) -> str:
        """Path of a run's file relative to the report's folder (``root``)."""
        return os.path.relpath(self.file(run), self.root or self.dir)

    @property
    def name(self) -> str:
        return str(self.manifest.get("study", self.dir.name))

    @property
    def runs(self) -> list[dict[str, Any]]:
        return self.manifest.get("runs", [])

    @property
    def metrics(self) -> dict[str, dict[str, Any]]:
        return self.manifest.get("metrics", {})

    def file(self, run: Mapping[str, Any]) -> Path:
        return self.dir / run["file"]


class UnreadableIndex(Exception):
    """A study folder whose ``manifest.json`` cannot be used; one line saying why."""


_RUN_KEYS = {"id": str, "status": str, "file": str}

#: Deepest nesting of arrays and objects a ``manifest.json`` may have; the runner
#: writes 4 (runs[i].metrics.name), a study's metric specs a few more.
MAX_MANIFEST_DEPTH = 32


def json_depth(text: str) -> int:
    """Deepest nesting of ``[`` and ``{`` in a JSON text, found without recursion.

    Brackets inside strings do not count (a string runs from an unescaped ``"`` to the
    next one). The text need not be valid JSON: this only bounds what
    :func:`json.loads`, which recurses once per level, would be asked to do.
    """
    depth = deepest = 0
    for m in _JSON_TOKENS.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth -= 1
    return deepest


_JSON_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"?|[\[\]{}]')


def load_index(study_dir: str | Path, problems: list[str] | None = None) -> StudyIndex:
    """Read a study folder's ``manifest.json`` and the ``run`` record of each run file.

    Parameters
    ----------
    study_dir : str or Path
    problems : list of str, optional
        Receives one line per run whose file is missing or unreadable; such a run gets
        the status ``missing`` or ``unreadable`` (never counted as ok).

    Raises
    ------
    UnreadableIndex
        When ``manifest.json`` is not a readable study index.
    """
    study_dir = Path(study_dir)
    problems = problems if problems is not None else []
    mpath = study_dir / "manifest.json"
    try:
        text = read_regular(mpath).decode("utf-8")
        depth = json_depth(text)
        if depth > MAX_MANIFEST_DEPTH:  # json.loads recurses: refuse before it does
            raise ValueError(f"nested {depth} levels deep, more than the "
                             f"{MAX_MANIFEST_DEPTH} a study index can have")
        manifest = json.loads(text)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UnreadableIndex(f"{mpath}: cannot read the study index: "
                              f"{getattr(exc, 'strerror', None) or exc}") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("runs", []), list):
        raise UnreadableIndex(f"{mpath}: not a study index (expected a mapping with a "
                              "list 'runs')")
    for k in ("metrics", "counts"):
        if not isinstance(manifest.get(k, {}), dict):
            raise UnreadableIndex(f"{mpath}: {k}: expected a mapping")
    for i, r in enumerate(manifest.get("runs", [])):
        if not isinstance(r, dict) or any(not isinstance(r.get(k), t) for k, t in _RUN_KEYS.items()):
            raise UnreadableIndex(f"{mpath}: runs[{i}]: expected a run entry with id, "
                                  "status and file")
        for k in ("metrics", "parameters", "timings", "labels"):
            if not isinstance(r.get(k, {}), dict):
                raise UnreadableIndex(f"{mpath}: runs[{i}].{k}: expected a mapping")
        r.setdefault("labels", {})
        r.setdefault("error", "")
        for k in ("metrics", "parameters", "timings"):
            try:
                r[k] = {n: unjson_float(v) for n, v in r.get(k, {}).items()}
            except (TypeError, ValueError):
                raise UnreadableIndex(f"{mpath}: runs[{i}].{k}: not numbers") from None
    index = StudyIndex(study_dir, manifest)
    for r in index.runs:
        path = index.file(r)
        if r["status"] == "pending":
            continue
        if not path.is_file():
            kind = file_kind(path.stat().st_mode) if path.exists() else None
            if kind is not None:  # a FIFO or a device would block or never end: not read
                problems.append(f"{path}: not a run file: it is {kind} (listed "
                                f"{r['status']} in {mpath})")
                r["status"], r["error"] = "unreadable", f"run file is {kind}"
                continue
            problems.append(f"{path}: run file missing (listed {r['status']} in {mpath})")
            r["status"], r["error"] = "missing", "run file missing"
            continue
        try:
            meta = archive.read_run_metadata(path)
            rec = archive.decode_run_record(meta["run"])
            hashes = json.loads(meta.get("provenance", {}).get("fmu_sha256", "{}"))
        except Exception as exc:  # noqa: BLE001 - any corruption of a file is one skipped run
            problems.append(f"{path}: unreadable run file ({type(exc).__name__}: {exc})")
            r["status"], r["error"] = "unreadable", "run file unreadable"
            continue
        params = canonical_parameters(rec.get("parameters", {}))
        info = rec.get("info") if isinstance(rec.get("info"), dict) else {}
        params[TWINS_KEY] = twins_value(params, info)
        index.parameters[r["id"]] = params
        index.fmu_hashes[r["id"]] = hashes if isinstance(hashes, dict) else {}
    index.manifest["counts"] = {s: sum(r["status"] == s for r in index.runs)
                                for s in ("ok", "failed", "pending", "missing", "unreadable")
                                if s in ("ok", "failed", "pending")
                                or any(r["status"] == s for r in index.runs)}
    return index


def study_dirs(root: str | Path) -> list[Path]:
    """``root`` if it is a study folder, else its sub-folders that are, by name."""
    root = Path(root)

    def has_index(d: Path) -> bool:  # a manifest that is a FIFO is reported by load_index
        m = d / "manifest.json"
        return m.exists() and not m.is_dir()

    if has_index(root):
        return [root]
    return sorted(p for p in root.iterdir() if has_index(p))


# --- choosing runs ------------------------------------------------------------------------


@dataclass
class Chosen:
    """A run picked for a figure, with its signals in the figures' columns."""

    study: StudyIndex = field(repr=False)
    run: dict[str, Any] = field(repr=False)
    t: np.ndarray = field(repr=False)
    signals: dict[str, np.ndarray] = field(repr=False)

    def cite(self) -> str:
        return f"{self.study.name} / [{self.run['id'][:10]}]({self.study.link(self.run)})"


def choose(studies: Sequence[StudyIndex], label: str) -> Chosen | None:
    """The run for ``label`` of :data:`PAPER_RUNS`, or None when the archive has none.

    The first alternative that any ok run meets is used, and exactly one run (one case,
    possibly archived in several studies) must meet it.

    Raises
    ------
    SelectionError
        When several different runs meet it (the archive holds a case the selection
        cannot tell apart: the report lists it as a problem).
    """
    for need in PAPER_RUNS[label]:
        if not select_all(studies, need):
            continue
        st, r = select_one(studies, need, f"*{label}*")
        t, signals = _read(st.file(r))
        return Chosen(st, r, t, signals)
    return None


@functools.lru_cache(maxsize=16)
def _read(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    arch = archive.read_run(path)
    return arch.t, plot_signals(arch.signals)


def _common(runs: Mapping[str, Chosen]) -> tuple[np.ndarray, dict[str, dict[str, np.ndarray]]]:
    """One time base for runs overlaid in one figure: the shortest run's."""
    n = min(c.t.size for c in runs.values())
    t = next(iter(runs.values())).t[:n]
    return t, {k: {col: a[:n] for col, a in c.signals.items()} for k, c in runs.items()}


# --- figures ------------------------------------------------------------------------------


@dataclass
class Figure:
    file: str
    caption: str
    runs: list[Chosen] = field(default_factory=list)


def _pick_all(studies: Sequence[StudyIndex], problems: list[str]) -> dict[str, Chosen | None]:
    """:func:`choose` for every label; an ambiguous one is a problem and not drawn."""
    pick: dict[str, Chosen | None] = {}
    for label in PAPER_RUNS:
        try:
            pick[label] = choose(studies, label)
        except SelectionError as exc:
            problems.append(str(exc))
            pick[label] = None
    return pick


def paper_figures(studies: Sequence[StudyIndex], out: Path,
                  problems: list[str] | None = None) -> tuple[list[Figure], list[str]]:
    """Figs. 1-8 for which the archive has the runs; and one line per figure it has not.

    A figure whose runs several different runs could be (an ambiguous selection) is not
    drawn either, and the reason goes to ``problems``.
    """
    from . import plots

    problems = problems if problems is not None else []
    before = len(problems)
    pick = _pick_all(studies, problems)
    figs: list[Figure] = []
    missing: list[str] = []

    def save(fig, name: str, caption: str, used: list[Chosen]) -> None:
        plots.save(fig, out / name)
        figs.append(Figure(name, caption, used))

    ambiguous = {p.split("*")[1] for p in problems[before:] if p.startswith("*")}

    def need(what: str, *labels: str) -> bool:
        absent = [lb for lb in labels if pick[lb] is None]
        unclear = [lb for lb in absent if lb in ambiguous]
        if unclear:
            missing.append(f"{what}: several different runs could be *"
                           + "*, *".join(unclear) + "* (see Skipped)")
        if len(unclear) < len(absent):
            missing.append(f"{what}: no ok run with the parameters of "
                           + "; ".join(f"*{lb}* ({describe(PAPER_RUNS[lb][0])})"
                                       for lb in absent if lb not in ambiguous))
        return not absent

    u = pick["unicycle"]
    if need("Figs. 1-3 (unicycle)", "unicycle"):
        save(plots.fig1_unicycle_path(u.t, u.signals), "fig1_unicycle_path.png",
             "Fig. 1: the unicycle's path against the reference circle.", [u])
        save(plots.fig2_unicycle_error(u.t, u.signals), "fig2_unicycle_error.png",
             "Fig. 2: position error e_r(t) (log scale).", [u])
        save(plots.fig3_unicycle_inputs(u.t, u.signals), "fig3_unicycle_inputs.png",
             "Fig. 3: inputs v(t), w(t).", [u])
    nominal = {k: pick[v] for k, v in (("tight R = 1e-12", "arm tight"),
                                        ("printed R = 1e-8", "arm printed")) if pick[v]}
    if need("Figs. 4, 5, 7 (arm, nominal)", "arm tight") or nominal:
        t, s = _common(nominal)
        used = list(nominal.values())
        save(plots.fig4_arm_positions(t, s), "fig4_arm_positions.png",
             "Fig. 4: joint positions against the references.", used)
        save(plots.fig5_arm_velocities(t, s), "fig5_arm_velocities.png",
             "Fig. 5: joint velocities against the references.", used)
        obs = next((c for c in nominal.values() if "x_hat" in c.signals), None)
        if obs is not None:
            save(plots.fig6_observer_error(obs.t, obs.signals), "fig6_observer_error.png",
                 "Fig. 6: observer estimation error, first 0.5 s.", [obs])
        else:
            missing.append("Fig. 6: the nominal arm runs recorded no observer estimates")
        save(plots.fig7_torques(t, s), "fig7_torques.png",
             "Fig. 7: torques (symmetric log scale above 100 N m).", used)
    mis = {k: pick[v] for k, v in (("(a) no integral action", "mismatch"),
                                    ("(b) integral, exact α_k", "integral exact"),
                                    ("(b') integral, printed α_k", "integral printed"))
           if pick[v]}
    if need("Fig. 8 (arm, mismatch)", "mismatch", "integral exact"):
        t, s = _common(mis)
        save(plots.fig8_mismatch(t, s), "fig8_mismatch.png",
             f"Fig. 8: q2 under mismatch over {STOP_MISMATCH:g} s, without and with integral "
             "action.", list(mis.values()))
    return figs, missing


def comparison_figures(studies: Sequence[StudyIndex], out: Path) -> list[Figure]:
    """Presets side by side, where the archive has both of a pair (an ambiguous pair is
    left out here: :func:`paper_figures` reports it)."""
    from . import plots

    pick = _pick_all(studies, [])
    figs = []
    pairs = [
        ("compare_arm_weights.png", ("printed R = 1e-8", "arm printed"), ("tight R = 1e-12", "arm tight"),
         "Printed weights (R = 1e-8 I2) against tight R = 1e-12 I2, nominal arm with "
         "observer: the printed R dominates P (erratum 6) and the arm does not track.",
         "nominal arm: printed weights against tight R", plots.ARM_TRACKING_ROWS),
        ("compare_integral_coefficients.png", ("exact α_k", "integral exact"),
         ("printed α_k", "integral printed"),
         "Integral action under mismatch with the exact α_k of eq. (23) against the "
         "printed ones (erratum 1): the printed coefficients integrate about twice as fast.",
         "mismatch, integral action: exact against printed α_k", plots.ARM_INTEGRAL_ROWS),
    ]
    for name, left, right, caption, title, rows in pairs:
        a, b = pick[left[1]], pick[right[1]]
        if a and b:
            fig = plots.side_by_side({left[0]: (a.t, a.signals), right[0]: (b.t, b.signals)},
                                     rows, title)
            plots.save(fig, out / name, tight=False)
            figs.append(Figure(name, caption, [a, b]))
    return figs


def _kind(st: StudyIndex) -> str | None:
    """The loop (arm, unicycle) of a study, from the channels of its first run file."""
    from .foxglove import read_schemas, schema_signal_names

    for r in st.runs:
        if r["status"] in ("ok", "failed") and st.file(r).exists():
            return kind_of(schema_signal_names(read_schemas(st.file(r))))
    return None


def _values(full: Mapping[str, float], keys: Sequence[str]) -> dict[str, float]:
    """The run's value of each key, under its own name or its legacy flat name."""
    out = {}
    for k in keys:
        name = k if k in full else next(iter(LEGACY_PARAMETERS.get(k, ())), None)
        if name in full:
            out[k] = full[name]
    return out


def sweep_figures(st: StudyIndex, out: Path) -> list[Figure]:
    """Each metric against each swept parameter of one study."""
    from . import plots, sweeps as sweep_plots

    runs = [r for r in st.runs if r["status"] in ("ok", "failed")]
    # A list design may set a key in some cases only: the others ran with the default.
    keys = sweep_plots.swept_keys(runs, together=False)
    runs = [{**r, "labels": {**_values(st.parameters.get(r["id"], {}), keys), **r["labels"]}}
            for r in runs]
    together = sweep_plots.varied_together(runs)
    keys = sweep_plots.swept_keys(runs)
    paper = PAPER_VALUES.get(_kind(st), {})
    if not keys or not st.metrics:
        return []
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", st.name)
    figs = []
    for k in keys:
        others = [o for o in keys if o != k]
        name_k = k if k in paper else next(iter(LEGACY_PARAMETERS.get(k, ())), k)
        fig = sweep_plots.line_figure(st.name, k, runs, st.metrics, others, UNITS,
                                      together.get(k, ()), paper.get(name_k))
        name = f"sweep_{slug}_{re.sub(r'[^A-Za-z0-9_.-]+', '_', k)}.png"
        plots.save(fig, out / name, tight=False)
        figs.append(Figure(name, f"{st.name}: every metric against {k}"
                           + (f", one line per {', '.join(others)}" if others else "") + "."))
    numeric = all(isinstance(r["labels"].get(k), (int, float)) for r in runs for k in keys)
    if len(keys) == 2 and sweep_plots.is_grid(keys[0], keys[1], runs):
        fig = sweep_plots.heatmap_figure(st.name, keys[0], keys[1], runs, st.metrics, UNITS)
        name = f"heatmap_{slug}.png"
        plots.save(fig, out / name, tight=False)
        figs.append(Figure(name, f"{st.name}: every metric over {keys[0]} × {keys[1]}."))
    elif len(keys) == 2 and numeric:
        fig = sweep_plots.scatter_figure(st.name, keys[0], keys[1], runs, st.metrics, UNITS)
        name = f"scatter_{slug}.png"
        plots.save(fig, out / name, tight=False)
        figs.append(Figure(name, f"{st.name}: every metric over {keys[0]} × {keys[1]}."))
    return figs


# --- Foxglove -----------------------------------------------------------------------------


def foxglove_layouts(studies: Sequence[StudyIndex], out: Path) -> list[tuple[str, str]]:
    """One layout per loop (arm, unicycle) from the first run file of that loop."""
    from .foxglove import build_layout, read_schemas, schema_signal_names

    written, seen = [], set()
    for st in studies:
        for r in st.runs:
            path = st.file(r)
            if r["status"] not in ("ok", "failed") or not path.exists():
                continue
            schemas = read_schemas(path)
            kind = kind_of(schema_signal_names(schemas))
            if kind is None or kind in seen:
                continue
            seen.add(kind)
            name = f"foxglove_layout_{kind}.json"
            layout = build_layout(kind, schemas)
            (out / name).write_text(json.dumps(layout, indent=1) + "\n", encoding="utf-8")
            written.append((name, st.link(r)))
    return written


# --- report.md ----------------------------------------------------------------------------


def format_value(v: Any) -> str:
    """A table cell: floats to 4 significant digits, the rest as text."""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, (int, float)):
        return f"{float(v):.4g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def _table(st: StudyIndex) -> list[str]:
    runs = st.runs
    keys: list[str] = []
    for r in runs:
        keys += [k for k in r["labels"] if k not in keys]
    keys = [k for k in keys if len({json.dumps(r["labels"].get(k), default=str) for r in runs}) > 1]
    metrics = list(st.metrics)
    failed = any(r["status"] not in ("ok", "pending") for r in runs)
    cols = ["run_id", "status"] + keys + metrics + (["error"] if failed else [])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in runs:
        cells = [f"[{r['id'][:10]}]({st.link(r)})", r["status"]]
        cells += [format_value(r["labels"].get(k, r["parameters"].get(k, ""))) for k in keys]
        cells += [format_value(r["metrics"].get(m, "")) for m in metrics]
        if failed:
            cells.append(format_value(r["error"]))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _figure_md(f: Figure) -> list[str]:
    lines = [f"![{f.caption}]({f.file})", "", f"*{f.caption}*"]
    if f.runs:
        lines[-1] += " Runs: " + "; ".join(c.cite() for c in f.runs) + "."
    return lines + [""]


def report_steps(root: str | Path) -> int:
    """How many times :func:`build_report` calls ``progress`` for ``root``."""
    root = Path(root)
    n = len(study_dirs(root)) if root.is_dir() else 0
    return 2 * n + 3


def build_report(root: str | Path, out: str | Path | None = None,
                 progress: Callable[[str], None] | None = None,
                 skipped: list[str] | None = None) -> Path:
    """Write the figures, the layouts and ``report.md`` into ``out``; returns report.md.

    Parameters
    ----------
    root : str or Path
        A study output folder, or a folder of them.
    out : str or Path, optional
        Folder to write into (default: ``root``); run links in report.md are relative
        to it.
    progress : callable, optional
        Called with a label after each step (:func:`report_steps` steps in all).
    skipped : list, optional
        Filled with one line per item of the archive that could not be read (an
        unreadable index, a missing or damaged run file): report.md lists them too,
        and none of them counts as ok.

    Raises
    ------
    FileNotFoundError
        If ``root`` holds no study index.
    """
    root = Path(root)
    dirs = study_dirs(root) if root.is_dir() else []
    if not dirs:
        raise FileNotFoundError(f"{root}: no manifest.json here or in a sub-folder "
                                "(write one with `taylor-npc run STUDY.yaml --out DIR`)")
    out = root if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    step = progress or (lambda label: None)
    problems: list[str] = []
    studies = []
    for d in dirs:
        try:
            studies.append(load_index(d, problems))
        except UnreadableIndex as exc:
            problems.append(f"{exc} (study skipped)")
            continue
        studies[-1].root = out
        step(f"read {d.name}")

    def drawn(what: str, make: Any, default: Any) -> Any:
        try:
            return make()
        except Exception as exc:  # noqa: BLE001 - a bad archive skips its figures only
            problems.append(f"{what} not drawn: {type(exc).__name__}: {exc}")
            return default
    # The report owns these names in out: a figure it no longer draws must not linger.
    for pattern in _OWNED:
        for stale in out.glob(pattern):
            stale.unlink()
    paper, missing = drawn("the paper's figures", lambda: paper_figures(studies, out, problems),
                           ([], []))
    step("paper's figures")
    compare = drawn("the preset comparison", lambda: comparison_figures(studies, out), [])
    step("comparison figures")
    layouts = drawn("the Foxglove layouts", lambda: foxglove_layouts(studies, out), [])
    step("Foxglove layouts")
    n_ok = sum(r["status"] == "ok" for s in studies for r in s.runs)
    n_failed = sum(r["status"] == "failed" for s in studies for r in s.runs)
    n_pending = sum(r["status"] == "pending" for s in studies for r in s.runs)
    md = [f"# Study report: {root.resolve().name}", "",
          f"Written by `taylor-npc report` from the archive alone: "
          f"{plural(len(studies), 'study')}, {plural(n_ok, 'run')} ok, {n_failed} failed"
          + (f", {n_pending} not run yet" if n_pending else "") + ". "
          "Numbers are rounded to 4 significant digits; `summary.csv` of each study has "
          "them in full.", ""]
    if paper:
        md += ["## The paper's figures", ""]
        for f in paper:
            md += _figure_md(f)
        if missing:
            md += ["Not drawn, for want of runs:", ""] + [f"* {m}" for m in missing] + [""]
    if compare:
        md += ["## Presets side by side", ""]
        for f in compare:
            md += _figure_md(f)
    from .claims import section as claims_section

    md += drawn("the claims section", lambda: claims_section(studies, out, _read, Figure,
                                                            problems)[0], [])
    md += ["## Studies", ""]
    for st in studies:
        m = st.manifest
        description = " ".join(str(m.get("description") or "").split())
        md += [f"### {st.name}", ""] + ([description, ""] if description else []) + [
               f"Folder `{os.path.relpath(st.dir, out)}/`: {plural(len(st.runs), 'run')}, "
               + ", ".join(f"{v} {k}" for k, v in m.get("counts", {}).items()) + ".", ""]
        if st.metrics:
            md += ["Metrics: " + "; ".join(
                f"`{k}` {v.get('description') or v.get('type', '')}" for k, v in st.metrics.items())
                + ".", ""]
        md += _table(st) + [""]
        for f in drawn(f"the sweep figures of {st.name}", lambda st=st: sweep_figures(st, out), []):
            md += _figure_md(f)
        step(f"figures of {st.name}")
    if layouts:
        md += ["## Foxglove", "",
               "Open a run file in Foxglove (or Lichtblick), then import the layout of its "
               "loop (Layouts, Import from file): it plots the same signals against the "
               "simulated time. Every run file of the same loop has the same fields.", ""]
        md += [f"* [`{name}`]({name}), made from `{example}`" for name, example in layouts] + [""]
    if not paper:
        md += ["## The paper's figures", "",
               "None drawn: no runs in this archive have the paper's parameters "
               "(`taylor_npc.report.document.PAPER_RUNS`; `make demo` makes them).", ""]
    if problems:
        md += ["## Skipped", "",
               f"{len(problems)} item(s) of the archive could not be read and are left out "
               "of this report:", ""] + [f"* {p}" for p in problems] + [""]
    path = out / REPORT
    path.write_text("\n".join(md), encoding="utf-8")
    if skipped is not None:
        skipped[:] = problems
    return path
