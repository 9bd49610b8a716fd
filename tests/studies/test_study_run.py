"""Running studies: local pool, failures, resume, retry, worker death, progress, CLI."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import subprocess

import numpy as np
import pytest

from study_helpers import cli, cli_env, write_study
from taylor_npc.archive.runs import read_index, read_run
from taylor_npc.studies.runner import plan_runs, run_study
from taylor_npc.studies.schema import load_study

METRICS = """\
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
  u_max: {type: max_control, signals: [controller.u]}
  ok: {type: met_limits, limits: {u_max: {max: 5}}}
"""


def study(tmp_path, design: str, extra: str = "", name: str = "study.yaml"):
    return load_study(write_study(tmp_path, design + METRICS + extra, name=name))


def mtimes(out):
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "runs").glob("*.mcap")}


def test_local_run_archives_every_run_with_correct_metrics(tmp_path):
    s = study(tmp_path, "design: {grid: {k: [1, 2, 4], r: [1, 2]}}\n")
    out = tmp_path / "out"
    res = run_study(s, out, workers=2, stream=None)
    assert (res.n_ok, res.n_failed, res.executed) == (6, 0, 6)
    files = sorted(p.name for p in (out / "runs").iterdir())
    assert files == sorted(f"{r['id']}.mcap" for r in res.runs)
    for r in res.runs:
        k, rr = r["parameters"]["k"], r["parameters"]["r"]
        # x = r (1 - exp(-k t)) on [0, 1]: e = r exp(-k t), rms = r sqrt((1 - e^{-2k}) / 2k)
        exact = rr * math.sqrt((1 - math.exp(-2 * k)) / (2 * k))
        # Trapezoidal rule on e^2 = r^2 exp(-2 k t), step 0.01: relative error
        # about (0.01 * 2k)^2 / 12 <= 5.3e-4 for k <= 4.
        assert r["metrics"]["e_rms"] == pytest.approx(exact, rel=(0.01 * 2 * k) ** 2 / 12 * 1.1)
        assert r["metrics"]["u_max"] == pytest.approx(k * rr)
        assert r["metrics"]["ok"] == float(k * rr <= 5)
        back = read_run(out / r["file"])
        assert back.run["status"] == "ok" and back.run["parameters"]["k"] == k
        assert back.metadata["study"]["file_sha256"] == hashlib.sha256(s.text.encode()).hexdigest()
        assert back.attachments["study.yaml"][1] == s.text.encode()
        np.testing.assert_allclose(back.signals["plant.x"], rr * (1 - np.exp(-k * back.t)))
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [row["run_id"] for row in rows] == [r["id"] for r in res.runs]
    assert {"k", "r", "e_rms", "u_max", "ok", "status"} <= set(rows[0])
    man = read_index(out)
    assert man["counts"] == {"ok": 6, "failed": 0, "pending": 0}
    assert [(r["id"], r["metrics"]) for r in man["runs"]] == [
        (r["id"], r["metrics"]) for r in res.runs]
    assert (out / "study.yaml").read_text() == s.text


def test_a_large_study_file_is_named_in_each_run_file_not_attached_whole(tmp_path):
    """A generated study over STUDY_ATTACH_BYTES (here padded by a comment) would be
    stored once per run: each run file names it instead (size, sha256, the folder's
    copy), and the copy in the study folder is that file."""
    from taylor_npc.studies.runner import STUDY_ATTACH_BYTES

    padding = "".join(f"# a generated study: line {i} of its padding\n" for i in range(2000))
    s = study(tmp_path, padding + "design: {grid: {k: [1, 2]}}\n")
    data = s.text.encode()
    assert len(data) > STUDY_ATTACH_BYTES
    out = tmp_path / "out"
    res = run_study(s, out, workers=1, stream=None)
    assert res.n_ok == 2
    for r in res.runs:
        back = read_run(out / r["file"])
        assert "study.yaml" not in back.attachments
        mime, raw = back.attachments["study/study.yaml.json"]
        named = json.loads(raw)
        assert mime == "application/json"
        assert (named["file"], named["bytes"], named["copy"]) == ("study.yaml", len(data),
                                                                   "study.yaml")
        assert named["sha256"] == back.metadata["study"]["file_sha256"] == hashlib.sha256(
            (out / named["copy"]).read_bytes()).hexdigest()
        assert out.joinpath("runs", r["file"].split("/")[-1]).stat().st_size < len(data)


def test_run_ids_depend_on_content_only(tmp_path):
    a = plan_runs(study(tmp_path, "design: {grid: {k: [1, 2]}}\n", name="a.yaml"))
    b = plan_runs(study(tmp_path, "design: {list: [{k: 2}, {k: 1}, {k: 1}]}\n", name="b.yaml"))
    assert [r.id for r in a] == [r.id for r in b][::-1]  # same cases, duplicate dropped
    c = plan_runs(study(tmp_path, "seed: 1\ndesign: {grid: {k: [1, 2]}}\n", name="c.yaml"))
    assert not {r.id for r in a} & {r.id for r in c}


def test_resume_runs_only_what_is_missing(tmp_path):
    out = tmp_path / "out"
    s1 = study(tmp_path, "design: {grid: {k: [1, 2]}}\n", name="s1.yaml")
    run_study(s1, out, workers=2, stream=None)
    before = mtimes(out)
    again = run_study(s1, out, workers=2, stream=None)
    assert again.executed == 0 and mtimes(out) == before
    s2 = study(tmp_path, "design: {grid: {k: [1, 2, 3]}}\n", name="s2.yaml")
    more = run_study(s2, out, workers=2, stream=None)
    assert more.executed == 1 and more.n_ok == 3
    after = mtimes(out)
    assert {k: after[k] for k in before} == before
    # A smaller study in the same folder keeps the other runs and says so.
    s3 = study(tmp_path, "design: {grid: {k: [1]}}\n", name="s3.yaml")
    buf = io.StringIO()
    fewer = run_study(s3, out, workers=1, stream=buf)
    assert fewer.executed == 0 and len(fewer.runs) == 1 and mtimes(out) == after
    assert "also holds 2 runs that are not part of this study" in buf.getvalue()
    assert len(read_index(out)["runs"]) == 1


def test_failed_runs_are_recorded_and_the_others_go_on(tmp_path):
    s = study(tmp_path, "design: {list: [{k: 1}, {fail: 1}, {blowup: 1}, {crash: 1}, {k: 3}]}\n")
    out = tmp_path / "out"
    res = run_study(s, out, workers=2, stream=None)
    status = {tuple(sorted(r["parameters"].items())): r for r in res.runs}
    assert [r["status"] for r in res.runs] == ["ok", "failed", "failed", "failed", "ok"]
    errs = [r["error"] for r in res.runs]
    assert errs[1] == "toy failure on purpose"
    assert errs[2].startswith("diverged: plant.x is [nan] at t = 0.5 s")
    assert errs[3] == "worker process died while running this case (exit code 3)"
    for r in res.runs:
        back = read_run(out / r["file"])
        assert back.run["status"] == r["status"] and back.run["error"] == r["error"]
        if r["status"] == "failed":
            assert back.run["metrics"]["ok"] == 0.0
    # The failure keeps its partial signals: a quarter of the run.
    assert read_run(out / res.runs[1]["file"]).t.size == 25
    index = read_index(out)["runs"]
    assert all(math.isnan(index[i]["metrics"]["e_rms"]) for i in (1, 2, 3))
    assert index[0]["metrics"]["e_rms"] > 0
    assert status  # keyed view built without error


def test_retry_failed_reruns_only_failed_runs(tmp_path, monkeypatch):
    s = study(tmp_path, "design: {list: [{k: 1}, {fail: 1}]}\n")
    out = tmp_path / "out"
    res = run_study(s, out, workers=1, stream=None)
    before = mtimes(out)
    ok_file, failed_file = (r["file"].split("/")[1] for r in res.runs)
    again = run_study(s, out, workers=1, stream=None)
    assert again.executed == 0 and mtimes(out) == before
    retry = run_study(s, out, workers=1, retry_failed=True, stream=None)
    assert retry.executed == 1
    after = mtimes(out)
    assert after[ok_file] == before[ok_file] and after[failed_file] != before[failed_file]


def test_seed_reaches_the_run(tmp_path):
    s = study(tmp_path, "parameters: {noise: 0.1}\ndesign: {grid: {seed: [1, 1, 2]}}\n")
    res = run_study(s, tmp_path / "out", workers=1, stream=None)
    assert len(res.runs) == 2  # seed 1 twice is one run
    x = [read_run(tmp_path / "out" / r["file"]).signals["plant.x"] for r in res.runs]
    assert not np.array_equal(x[0], x[1])


def test_one_worker_and_two_workers_give_identical_files(tmp_path):
    s = study(tmp_path, "parameters: {noise: 0.01}\ndesign: {grid: {k: [1, 2, 3], seed: [4, 5]}}\n")
    a = run_study(s, tmp_path / "a", workers=1, stream=None)
    b = run_study(s, tmp_path / "b", workers=2, stream=None)
    assert [r["id"] for r in a.runs] == [r["id"] for r in b.runs]
    for ra, rb in zip(a.runs, b.runs):
        assert ra["metrics"] == rb["metrics"]
        xa, xb = read_run(tmp_path / "a" / ra["file"]), read_run(tmp_path / "b" / rb["file"])
        for k in xa.signals:
            np.testing.assert_array_equal(xa.signals[k], xb.signals[k])


def test_progress_bar_and_summary(tmp_path):
    s = study(tmp_path, "design: {list: [{k: 1}, {fail: 1}, {k: 2}]}\n")
    buf = io.StringIO()
    run_study(s, tmp_path / "out", workers=1, stream=buf)
    lines = buf.getvalue().strip().splitlines()
    assert lines[-1].startswith("[") and "3/3 runs done, 1 failed" in lines[-1]
    assert "ETA" in lines[-1] and "runs/s" in lines[-1]


def test_cli_summary_table_and_exit_status(tmp_path):
    p = write_study(tmp_path, "design: {list: [{k: 1}, {fail: 1}]}\n" + METRICS)
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(p), "--out", str(out), "--workers", "2"),
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1  # finished, with a failed run
    table = proc.stdout.splitlines()
    assert table[0].split() == ["run", "status", "k", "fail", "e_rms", "u_max", "ok", "error"]
    assert table[2].split()[1:3] == ["ok", "1"]
    assert "toy failure on purpose" in table[3]
    assert "2 runs: 1 ok, 1 failed" in proc.stdout
    assert "2/2 runs done, 1 failed" in proc.stderr


def test_second_runner_on_the_same_folder_is_refused(tmp_path):
    from taylor_npc.studies.lock import OutputLock
    from taylor_npc.studies.runner import StudyDirError

    s = study(tmp_path, "design: {grid: {k: [1]}}\n")
    out = tmp_path / "out"
    out.mkdir()
    lock = OutputLock(out)
    try:
        with pytest.raises(StudyDirError, match="in use"):
            run_study(s, out, workers=1, stream=None)
    finally:
        lock.release()


def test_fmu_hashes_and_model_descriptions_are_archived(tmp_path):
    import zipfile

    fmu = tmp_path / "toy.fmu"

    def make_fmu(text: str) -> str:
        with zipfile.ZipFile(fmu, "w") as z:
            z.writestr("modelDescription.xml", text)
        return hashlib.sha256(fmu.read_bytes()).hexdigest()

    sha = make_fmu('<fmiModelDescription modelName="toy" guid="{1}"/>')
    header = ("study: toy\nsystem: {backend: python, callable: \"toy_system:make\", "
              f"options: {{with_fmu: \"{fmu}\"}}}}\n")
    p = write_study(tmp_path, "design: {grid: {k: [1]}}\n", header=header)
    s = load_study(p)
    res = run_study(s, tmp_path / "out", workers=1, stream=None)
    back = read_run(tmp_path / "out" / res.runs[0]["file"])
    assert back.attachments["toy/modelDescription.xml"] == (
        "application/xml", b'<fmiModelDescription modelName="toy" guid="{1}"/>')
    assert json.loads(back.metadata["provenance"]["fmu_sha256"]) == {"toy": sha}
    index = read_index(tmp_path / "out")
    assert index["fmus"] == {str(fmu.resolve()): sha}
    assert index["runs"][0]["fmu_sha256"] == {"toy": sha}
    # Another FMU under the same name is another system: new run ids.
    make_fmu('<fmiModelDescription modelName="toy" guid="{2}"/>')
    assert plan_runs(load_study(p))[0].id != res.runs[0]["id"]


def test_changed_metrics_are_recomputed_from_the_archive_without_rerunning(tmp_path):
    out = tmp_path / "out"
    s1 = study(tmp_path, "design: {grid: {k: [1, 2]}}\n", name="s1.yaml")
    run_study(s1, out, workers=1, stream=None)
    before = mtimes(out)
    p2 = write_study(tmp_path, "design: {grid: {k: [1, 2]}}\n" + METRICS
                     + "  e_max: {type: max_error, signals: [plant.x], references: [reference.r]}\n",
                     name="s2.yaml")
    res = run_study(load_study(p2), out, workers=1, stream=None)
    assert res.executed == 0 and mtimes(out) == before
    assert [r["metrics"]["e_max"] for r in res.runs] == [1.0, 1.0]  # |x - r| at t = 0
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [float(row["e_max"]) for row in rows] == [1.0, 1.0]


def test_out_that_is_a_file_is_refused_before_anything_runs(tmp_path):
    from taylor_npc.studies.runner import StudyDirError

    s = study(tmp_path, "design: {grid: {k: [1]}}\n")
    f = tmp_path / "out"
    f.write_text("not a folder")
    with pytest.raises(StudyDirError, match="not a folder"):
        run_study(s, f, workers=1, stream=None)
    assert f.read_text() == "not a folder"


def test_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    import socket

    with socket.socket() as sock:  # a local port that nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    p = write_study(tmp_path, "design: {grid: {k: [1]}}\n" + METRICS)
    env = {**cli_env(), "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    proc = subprocess.run(cli("run", str(p), "--out", str(tmp_path / "out"), "--scheduler",
                              f"tcp://127.0.0.1:{port}"), env=env, capture_output=True,
                          text=True, timeout=900)  # a hang guard, not a speed limit
    assert proc.returncode == 2
    # A port where nothing listens is refused at once, not after distributed's retries.
    assert proc.stderr.strip().splitlines() == [
        f"taylor-npc run: cannot reach the Dask scheduler at tcp://127.0.0.1:{port}: "
        "Connection refused"]


def test_workers_see_the_environment_of_each_study(tmp_path, monkeypatch):
    # A process that runs several studies (the demo, a notebook) may change its
    # environment in between (e.g. where the FMUs are): each study's workers see it.
    s = study(tmp_path, "design: {grid: {k: [1]}}\n")
    monkeypatch.delenv("TOY_REFERENCE_OFFSET", raising=False)
    a = run_study(s, tmp_path / "a", workers=1, stream=None)
    monkeypatch.setenv("TOY_REFERENCE_OFFSET", "10")
    b = run_study(s, tmp_path / "b", workers=1, stream=None)
    ra = read_run(tmp_path / "a" / a.runs[0]["file"]).signals["reference.r"]
    rb = read_run(tmp_path / "b" / b.runs[0]["file"]).signals["reference.r"]
    assert ra[0] == 1.0 and rb[0] == 11.0
