"""What a study run prints: the progress bar and the summary table."""

from __future__ import annotations

import json
import math
import time
from typing import IO, Any

from ..common.wording import plural
from .index import SUMMARY, StudyOutcome, summary_columns
from .schema import Study

__all__ = ["Progress", "format_table", "summary_table"]

#: Seconds between two redraws of the bar on a terminal, and between two lines elsewhere.
TTY_EVERY_S = 0.1
LINE_EVERY_S = 2.0


class Progress:
    """A one-line progress bar on a terminal, periodic lines otherwise."""

    def __init__(self, total: int, already: int, stream: IO[str] | None) -> None:
        self.total, self.already, self.stream = total, already, stream
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self._last_line = -1.0
        self._printed_done = False

    def update(self, ok: bool, final: bool = False) -> None:
        if not final:
            self.done += 1
            self.failed += 0 if ok else 1
        if self.stream is None or (final and self._printed_done):
            return
        now = time.monotonic()
        todo = self.total - self.already
        finished = self.already + self.done
        # a line every 2 s, or on a terminal a redraw at most every 0.1 s: hundreds of
        # short runs a second would otherwise redraw the bar hundreds of times, on a
        # core the workers need
        every = TTY_EVERY_S if self.tty else LINE_EVERY_S
        if not final and now - self._last_line < every and self.done < todo:
            return
        self._last_line = now
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (todo - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * finished / self.total) if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        eta_s = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60:d}:{int(eta) % 60:02d}"
        line = (f"[{bar}] {finished}/{plural(self.total, 'run')} done, {self.failed} failed, "
                f"{rate:.2f} runs/s, ETA {eta_s}")
        self._printed_done = self.done == todo
        if self.tty:
            self.stream.write("\r" + line + ("\n" if final or self.done == todo else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.4g}"
    return str(v)


def format_table(rows: list[dict[str, Any]], columns: list[str], max_rows: int = 40) -> str:
    """A plain-text table; long tables show their head and tail."""
    shown = rows if len(rows) <= max_rows else rows[: max_rows // 2] + rows[-max_rows // 2:]
    cells = [[_fmt(r.get(c, "")) for c in columns] for r in shown]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)),
             "  ".join("-" * w for w in widths)]
    for k, row in enumerate(cells):
        if len(rows) > max_rows and k == max_rows // 2:
            lines.append(f"... {len(rows) - max_rows} more rows in {SUMMARY} ...")
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)))
    return "\n".join(lines)




def summary_table(study: Study, outcome: StudyOutcome) -> str:
    """The terminal summary: one row per run, then the counts."""
    keys, metric_names = summary_columns(study, outcome.runs)
    labelled = {k for r in outcome.runs for k in r["labels"]}
    members = {p for g in labelled if g in study.groups for p in study.groups[g].parameters}
    for spec in (study.design.get("optimize") or {}).get("parameters", {}).values():
        members |= set(spec.get("sets", ()))  # shown under the optimiser's name (R)
    # Show what varies (fixed values would repeat on every row), groups by their level.
    varying = [k for k in keys if k not in members]
    varying = [k for k in varying
               if len({json.dumps(r["labels"].get(k, r["parameters"].get(k)), default=str)
                       for r in outcome.runs}) > 1]
    rows = []
    for r in outcome.runs:
        row = {"run": r["id"][:10], "status": r["status"]}
        for k in varying:
            row[k] = r["labels"].get(k, r["parameters"].get(k, ""))
        row.update(r["metrics"])
        row["error"] = (r["error"][:60] + "...") if len(r["error"]) > 60 else r["error"]
        rows.append(row)
    cols = ["run", "status"] + varying + metric_names + (["error"] if outcome.n_failed else [])
    text = format_table(rows, cols)
    text += (f"\n{plural(len(outcome.runs), 'run')}: {outcome.n_ok} ok, {outcome.n_failed} failed; "
             f"{outcome.executed} executed now in {outcome.wall_s:.1f} s. "
             f"Results in {outcome.out_dir}/{SUMMARY}")
    return text

