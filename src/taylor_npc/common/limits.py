"""Default limits on the work one command may ask for, checked at validation.

Each limit refuses a study or system file before anything is allocated or run, with
one line giving the count and the limit. They are far above any study the project
ships and far below what exhausts a shared machine; where a user may legitimately need
more, a study key (``limits:``) or a command-line flag raises them. The limits of the
YAML reader itself (size, nesting, alias expansion) are in
:mod:`taylor_npc.common.yaml_marks`.
"""

from __future__ import annotations

__all__ = ["MAX_RUNS", "MAX_SAMPLES", "RUN_TIMEOUT_S"]

#: Runs of one study's design (``limits.runs`` in a study file, ``--max-runs``).
MAX_RUNS = 100_000

#: Samples of one run, (stop - start) / step: 10^7 samples of a few signals are
#: several hundred MB in memory (``limits.samples`` in a study file, ``--max-samples``).
MAX_SAMPLES = 10_000_000

#: Wall-clock seconds one run of a study may take before its worker is killed and the
#: run recorded failed (``executor.run_timeout``, ``--run-timeout``; 0 for no limit).
RUN_TIMEOUT_S = 3600.0
