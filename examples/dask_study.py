"""A study on a Dask cluster: here a LocalCluster of two worker processes.

Any scheduler address works the same (``taylor-npc run STUDY.yaml --out DIR --scheduler
tcp://host:8786`` from the shell); each worker must have taylor-npc and the FMUs at the
same paths. Workers run one task at a time (``threads_per_worker=1``): a run is
CPU-bound Python, and FMUs are not assumed to be thread-safe.

``python examples/dask_study.py [STUDY.yaml] [OUT]`` (default: the README's
``my-study.yaml`` into ``results/my-theta-dask``).
"""

import logging
import sys

from dask.distributed import LocalCluster

from taylor_npc import load_study, run_study

study_file = sys.argv[1] if len(sys.argv) > 1 else "my-study.yaml"
out = sys.argv[2] if len(sys.argv) > 2 else "results/my-theta-dask"

if __name__ == "__main__":
    study = load_study(study_file)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        outcome = run_study(study, out, scheduler=cluster.scheduler_address, stream=None)
    for r in outcome.runs:
        print(f"{r['parameters']['controller.theta']:5g}  {r['status']}  e_rms = {r['metrics']['e_rms']:.4g} rad")
    print(f"{len(outcome.runs)} runs on the cluster, {outcome.n_failed} failed -> {out}")
