"""A study's archive into numpy and pandas: the index, one run's signals, every metric.

``python examples/archive_to_pandas.py [DIR]`` (default results/arm, which the README's
quick start writes with ``taylor-npc run studies/arm-nominal-observer.yaml --out results/arm``).
"""

import sys
from pathlib import Path

import pandas as pd

from taylor_npc import read_index, read_run

out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/arm")
index = read_index(out)                       # manifest.json: one entry per run
runs = pd.DataFrame([{"run": r["id"][:10], **r["parameters"], **r.get("metrics", {})}
                     for r in index["runs"]]).set_index("run")
print(runs[["controller.R_11", "e_rms", "tau_max"]].to_string(float_format="%.4g"))

tight = next(r for r in index["runs"] if r["parameters"]["controller.R_11"] == 1e-12)
run = read_run(out / tight["file"])           # numpy arrays under their FMU names
signals = pd.DataFrame(run.signals, index=pd.Index(run.t, name="t"))
e1 = signals["plant.q1"] - signals["reference.q_ref1"]
print(f"{len(signals)} samples x {signals.shape[1]} signals; max |e1| after 1 s: "
      f"{e1[e1.index >= 1.0].abs().max():.2e} rad")
print("attachments:", ", ".join(sorted(run.attachments)))
