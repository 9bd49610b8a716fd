"""Run identity and provenance from what actually ran (issue 19, point 1 and 5).

The shipped study ``studies/native/arm-twins.yaml`` (shortened to 0.05 s) runs every
case on the Python FMUs and on their native C twins, built by the real builds. One
archive goes through: a first run; a rerun with nothing to do; one native FMU rebuilt
with other bytes (its declaration's description changed, so the build writes another
model description and GUID); a rerun. Each test asserts one part of what was observed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from pathlib import Path

import pytest
import yaml

from taylor_npc.archive.runs import read_run, read_run_metadata
from taylor_npc.studies import execute
from taylor_npc.studies.runner import plan_runs, run_study
from taylor_npc.studies.schema import load_study

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / "studies" / "native" / "arm-twins.yaml"
SYSTEM = ROOT / "studies" / "systems" / "arm.yaml"
CHANGED = "rebuilt for the provenance test"


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _description(fmu: Path) -> bytes:
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml")


def _fmu_dir(tmp: Path, fmus: dict, native_fmus: dict) -> Path:
    """A folder for $TAYLOR_NPC_FMU_DIR: links to the session's Python FMUs (never
    changed here) and copies of the native twins (one of them is rebuilt)."""
    d = tmp / "fmus"
    (d / "native").mkdir(parents=True)
    for p in fmus.values():
        (d / p.name).symlink_to(p)
    for p in native_fmus.values():
        shutil.copy2(p, d / "native" / p.name)
    return d


def _short_study(tmp: Path, source: Path, stop: float, body: dict | None = None) -> Path:
    doc = yaml.safe_load(source.read_text())
    doc["system"] = str(SYSTEM)
    doc["parameters"] = {**doc.get("parameters", {}), "experiment.stop": stop}
    doc.update(body or {})
    # A metric window that starts after the shortened run is refused at validation.
    doc["metrics"] = {k: {kk: v for kk, v in m.items() if kk != "window"}
                      for k, m in doc["metrics"].items()}
    p = tmp / source.name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def _files(out: Path) -> dict[str, int]:
    return {p.stem: p.stat().st_mtime_ns for p in (out / "runs").glob("*.mcap")}


# One xdist worker runs this module: its module-scoped fixture is built once.
pytestmark = pytest.mark.xdist_group("provenance")


@pytest.fixture(scope="module")
def story(tmp_path_factory, fmus, native_fmus):
    """What the archive looked like after each step (the steps run once, in order)."""
    from taylor_npc.fmi import native

    tmp = tmp_path_factory.mktemp("provenance")
    fmu_dir = _fmu_dir(tmp, fmus, native_fmus)
    mp = pytest.MonkeyPatch()
    mp.setenv("TAYLOR_NPC_FMU_DIR", str(fmu_dir))
    try:
        path = _short_study(tmp, STUDY, 0.05)
        out = tmp / "out"
        s = {"fmu_dir": fmu_dir, "out": out, "study": path}
        first = run_study(load_study(path), out, workers=2, stream=None)
        assert all(r["status"] == "ok" for r in first.runs), [r["error"] for r in first.runs]
        s["first"] = first
        s["files_1"] = _files(out)
        # The files as they were for the first run (the plant is rebuilt below).
        s["files_then"] = {str(f.resolve()): (_sha(f), _description(f))
                           for f in fmu_dir.rglob("*.fmu")}
        s["index_1"] = {n: (out / n).read_bytes() for n in ("summary.csv", "manifest.json")}
        again = run_study(load_study(path), out, workers=2, stream=None)
        s["again"] = again
        s["index_2"] = {n: (out / n).read_bytes() for n in ("summary.csv", "manifest.json")}

        original = native.declaration

        def declared(name):
            root = original(name)
            root.set("description", f"{root.get('description', '')} ({CHANGED})")
            return root

        mp.setattr(native, "declaration", declared)
        target = fmu_dir / "native" / "TwoLinkArm.fmu"
        s["plant_before"] = _sha(target)
        native.build_native(["TwoLinkArm"], fmu_dir / "native")
        s["plant_after"] = _sha(target)
        s["plan_3"] = plan_runs(load_study(path))
        third = run_study(load_study(path), out, workers=2, stream=None)
        assert all(r["status"] == "ok" for r in third.runs), [r["error"] for r in third.runs]
        s["third"] = third
        s["files_3"] = _files(out)
        yield s
    finally:
        mp.undo()


def _twins(run: dict) -> str:
    return run["labels"]["fmus"]


def test_each_run_records_and_attaches_the_fmus_it_loaded(story):
    """Native runs carry the native hashes, paths and model descriptions; Python runs
    the Python ones; every run file attaches the system file and names its hash."""
    native_dir = story["fmu_dir"] / "native"
    first = story["first"]
    assert sorted(_twins(r) for r in first.runs) == ["native"] * 4 + ["python"] * 4
    for r in first.runs:
        back = read_run(story["out"] / r["file"])
        prov = back.metadata["provenance"]
        files = {n: Path(p) for n, p in json.loads(prov["fmu_files"]).items()}
        assert set(files) == {"reference", "controller", "plant"}
        for name, f in files.items():
            assert (f.parent == native_dir.resolve()) == (_twins(r) == "native"), (name, f)
        then = story["files_then"]
        assert json.loads(prov["fmu_sha256"]) == {n: then[str(f)][0] for n, f in files.items()}
        assert r["fmu_sha256"] == json.loads(prov["fmu_sha256"])  # the manifest's entry
        for name, f in files.items():
            media, xml = back.attachments[f"{name}/modelDescription.xml"]
            assert media == "application/xml" and xml == then[str(f)][1]
            tool = "taylor-npc native" if _twins(r) == "native" else "PythonFMU"
            assert f'generationTool="{tool}'.encode() in xml, (name, xml[:300])
        assert back.attachments["system/arm.yaml"] == ("application/yaml", SYSTEM.read_bytes())
        assert json.loads(prov["system_file"]) == {"path": str(SYSTEM.resolve()),
                                                   "sha256": _sha(SYSTEM)}
        assert back.attachments["arm-twins.yaml"][1] == story["study"].read_bytes()
        assert {"packages", "python", "platform"} <= set(prov)
    manifest = json.loads(story["index_1"]["manifest.json"])
    loaded = {p for r in first.runs for p in json.loads(
        read_run_metadata(story["out"] / r["file"])["provenance"]["fmu_files"]).values()}
    assert set(manifest["fmus"]) == loaded and len(loaded) == 6


def test_a_rerun_with_nothing_to_do_leaves_the_index_byte_identical(story):
    assert story["again"].executed == 0
    assert story["index_2"] == story["index_1"]
    rows = story["index_1"]["summary.csv"].decode().splitlines()
    header = rows[0].split(",")
    walls = [row.split(",")[header.index("wall_s")] for row in rows[1:]]
    assert len(walls) == 8 and all(float(w) > 0 for w in walls)
    for r in json.loads(story["index_2"]["manifest.json"])["runs"]:
        assert {"run_s", "write_s", "total_s"} <= set(r["timings"]), r["timings"]


def test_a_rebuilt_native_fmu_reruns_exactly_the_runs_that_loaded_it(story):
    assert story["plant_after"] != story["plant_before"]
    before = {r["id"]: _twins(r) for r in story["first"].runs}
    after = {r.id: r.labels["fmus"] for r in story["plan_3"]}
    # The Python runs keep their ids; every native run loads the rebuilt plant: new ids.
    assert {i for i, t in after.items() if t == "python"} == {
        i for i, t in before.items() if t == "python"}
    assert not {i for i, t in after.items() if t == "native"} & set(before)
    assert story["third"].executed == 4
    new = set(story["files_3"]) - set(story["files_1"])
    assert new == {i for i, t in after.items() if t == "native"}
    assert {i: story["files_3"][i] for i in story["files_1"]} == story["files_1"]  # untouched
    for i in new:
        back = read_run(story["out"] / "runs" / f"{i}.mcap")
        hashes = json.loads(back.metadata["provenance"]["fmu_sha256"])
        assert hashes["plant"] == story["plant_after"]
        assert CHANGED.encode() in back.attachments["plant/modelDescription.xml"][1]
        assert CHANGED.encode() not in back.attachments["controller/modelDescription.xml"][1]


def _one_run_task(tmp: Path, fmu_dir: Path):
    """The task of a one-run native study (0.01 s) planned with ``fmu_dir``."""
    from taylor_npc.studies.runner import _make_tasks

    path = _short_study(tmp, STUDY, 0.01, {"design": {"list": [
        {"mismatch": "nominal", "fmus": "native"}]}})
    (tmp / "runs").mkdir()
    study = load_study(path)
    (task,) = _make_tasks(study, plan_runs(study), tmp / "runs")
    return task


def test_a_worker_that_resolves_other_fmus_records_a_failure_naming_both(
        tmp_path, fmus, native_fmus, monkeypatch):
    """A Dask worker with another $TAYLOR_NPC_FMU_DIR would load other files than the
    ones hashed into the run's id: the run fails and says which, it never runs."""
    planned_dir = _fmu_dir(tmp_path / "a", fmus, native_fmus)
    other_dir = _fmu_dir(tmp_path / "b", fmus, native_fmus)
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(planned_dir))
    task = _one_run_task(tmp_path, planned_dir)
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(other_dir))
    monkeypatch.setattr(execute, "_SYSTEM_CACHE", {})  # a fresh worker process
    out = execute.execute_run(task)
    assert out["status"] == "failed"
    assert str(other_dir.resolve() / "native") in out["error"]
    assert str(planned_dir.resolve() / "native") in out["error"]
    back = read_run(task.out_path)
    assert back.t.size == 0 and back.run["status"] == "failed"


def test_an_fmu_rebuilt_after_planning_is_refused(tmp_path, fmus, native_fmus, monkeypatch):
    fmu_dir = _fmu_dir(tmp_path, fmus, native_fmus)
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(fmu_dir))
    task = _one_run_task(tmp_path, fmu_dir)
    plant = fmu_dir / "native" / "TwoLinkArm.fmu"
    st = plant.stat()
    os.utime(plant, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    monkeypatch.setattr(execute, "_SYSTEM_CACHE", {})
    out = execute.execute_run(task)
    assert out["status"] == "failed"
    assert out["error"] == (f"plant: {plant.resolve()} changed after the study was planned "
                            "(rebuilt while it ran?); run the study again to plan with the "
                            "new file")


def test_package_versions_are_what_importlib_metadata_says():
    """Read from each metadata file's header (archive.runs._version), the same as
    importlib.metadata.version; "not installed" for a package that is not."""
    from importlib import metadata

    from taylor_npc.archive import runs

    found = runs.package_versions()
    assert list(found) == list(runs._PACKAGES)
    for name, version in found.items():
        try:
            assert version == metadata.version(name), name
        except metadata.PackageNotFoundError:
            assert version == "not installed", name
