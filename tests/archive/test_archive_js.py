"""A run file read by an independent implementation: the official TypeScript MCAP
reader (@mcap/core, the library Foxglove opens MCAP files with), run by node.

Skipped where node/npm are missing or npm cannot install the pinned packages."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from taylor_npc.archive.runs import read_run, write_run
from taylor_npc.common.records import RunResult

JS = Path(__file__).resolve().parents[1] / "js"


@pytest.fixture(scope="module")
def mcap_js(tmp_path_factory):
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("node and npm are needed for the TypeScript MCAP reader")
    d = tmp_path_factory.mktemp("mcapjs")
    for name in ("package.json", "read_mcap.js"):
        shutil.copy(JS / name, d / name)
    proc = subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--silent"], cwd=d,
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.skip(f"npm could not install @mcap/core: {proc.stderr.strip()[-300:]}")
    return d


def test_typescript_reader_reads_what_python_wrote(tmp_path, mcap_js):
    t = np.arange(0, 51) * 0.01
    res = RunResult(t, {"plant.q1": np.sin(t), "controller.tau1": 100 * np.cos(t),
                        "e": np.exp(-t)})
    meta = {"study": {"name": "s"}, "run": {"id": "x", "status": "ok"},
            "provenance": {"python": "3"}}
    att = {"s.yaml": ("application/yaml", b"study: s\n")}
    p = tmp_path / "run.mcap"
    write_run(p, res, meta, att)
    proc = subprocess.run(["node", str(mcap_js / "read_mcap.js"), str(p)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    js = json.loads(proc.stdout)
    assert js["channels"] == [{"topic": "/signals", "enc": "json", "schemaId": 1}]
    assert js["schemas"][0]["encoding"] == "jsonschema"
    assert js["schemas"][0]["schema"] == read_run(p).schemas["/signals"]
    assert js["messages"] == 51
    for i, row in enumerate(js["rows"]):
        assert int(row["log_time"]) == round(t[i] * 1e9) and row["sequence"] == i
        assert row["data"]["t"] == t[i]
        assert row["data"]["plant"]["q1"] == res.signals["plant.q1"][i]  # exact in JS too
        assert row["data"]["controller"]["tau1"] == res.signals["controller.tau1"][i]
        assert row["data"]["e"] == res.signals["e"][i]
    assert {m["name"]: m["data"] for m in js["metadata"]} == meta
    assert [(a["name"], a["mediaType"], base64.b64decode(a["data"])) for a in js["attachments"]] \
        == [("s.yaml", "application/yaml", b"study: s\n")]
