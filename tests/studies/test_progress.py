"""The progress bar redraws at most every TTY_EVERY_S on a terminal (studies/progress.py)."""

from __future__ import annotations

import io

from taylor_npc.studies import progress
from taylor_npc.studies.progress import TTY_EVERY_S, Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_bar_is_redrawn_at_most_ten_times_a_second_and_always_at_the_end(monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: now[0])
    out = Terminal()
    bar = Progress(1000, 0, out)
    for i in range(1000):  # 1000 runs in one second of the (controlled) clock
        now[0] += 0.001
        bar.update(ok=i % 100 != 0)
    bar.update(True, final=True)
    draws = out.getvalue().split("\r")[1:]
    assert 10 <= len(draws) <= 1 + 1.0 / TTY_EVERY_S + 1  # the first, one per 0.1 s, the last
    assert draws[-1].startswith("[" + "#" * 30 + "] 1000/1000 runs done, 10 failed")
    assert draws[-1].endswith("\n") and out.getvalue().count("\n") == 1
