"""MCAP run files: written atomically, read back equal by the reader API."""

from __future__ import annotations

import json
import math
import os

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from taylor_npc.archive.runs import read_run, read_run_metadata, write_run
from taylor_npc.common.records import RunResult


@pytest.fixture
def result(rng):
    t = np.arange(0, 201) * 0.005
    return RunResult(t, {
        "plant.q1": np.sin(t), "plant.q2": rng.standard_normal(t.size),
        "controller.tau": rng.standard_normal((t.size, 2)) * 1e3,
        "e_r": np.exp(-t) * 1e-300,  # tiny values must survive the text round trip
    })


META = {"study": {"name": "s", "file": "s.yaml"},
        "run": {"id": "abc", "status": "ok", "parameters": json.dumps({"h": 0.01})},
        "provenance": {"packages": json.dumps({"numpy": np.__version__})}}
ATT = {"s.yaml": ("application/yaml", b"study: s\n"),
       "plant/modelDescription.xml": ("application/xml", b"<fmiModelDescription/>")}


def test_round_trip_every_channel_metadata_and_attachment(tmp_path, result):
    p = tmp_path / "run.mcap"
    write_run(p, result, META, ATT)
    back = read_run(p)
    np.testing.assert_array_equal(back.t, result.t)
    assert set(back.signals) == set(result.signals)
    for k, v in result.signals.items():
        np.testing.assert_array_equal(back.signals[k], v)  # bit-exact
    assert back.metadata == META
    assert back.attachments == ATT
    assert set(back.schemas) == {"/signals"}
    props = back.schemas["/signals"]["properties"]
    assert set(props) == {"t", "plant", "controller", "e_r"}
    assert set(props["plant"]["properties"]) == {"q1", "q2"}


def test_messages_follow_their_json_schema_and_log_time_is_sim_time(tmp_path, result):
    p = tmp_path / "run.mcap"
    write_run(p, result, META, ATT)
    with open(p, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        counts = {}
        for schema, channel, msg in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            obj = json.loads(msg.data)
            jsonschema.validate(obj, json.loads(schema.data))
            assert msg.log_time == round(obj["t"] * 1e9) == msg.publish_time
            assert msg.sequence == counts.get(channel.topic, 0)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            # Foxglove's message path /signals.plant.q1 is this nested field.
            assert obj["plant"]["q1"] == result.signals["plant.q1"][msg.sequence]
    assert counts == {"/signals": 201}


def test_non_finite_values_are_null_and_read_as_nan(tmp_path):
    t = np.array([0.0, 1.0, 2.0])
    r = RunResult(t, {"x": np.array([1.0, np.inf, np.nan]), "v": np.array([[1, np.nan]] * 3)})
    p = tmp_path / "nan.mcap"
    write_run(p, r, META)
    with open(p, "rb") as f:
        msgs = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages()]
    assert msgs[1]["x"] is None and msgs[0]["v"] == [1.0, None]
    back = read_run(p)
    assert back.signals["x"][0] == 1.0 and np.isnan(back.signals["x"][1:]).all()
    assert np.isnan(back.signals["v"][:, 1]).all()


def test_metadata_only_read_and_run_without_signals(tmp_path):
    p = tmp_path / "empty.mcap"
    write_run(p, None, META, ATT)
    assert read_run_metadata(p) == META
    back = read_run(p)
    assert back.t.size == 0 and back.signals == {} and back.attachments == ATT


def test_write_is_atomic(tmp_path, result):
    p = tmp_path / "run.mcap"
    before_zero = RunResult(result.t - 1.0, result.signals)
    with pytest.raises(ValueError, match="unsigned"):  # fails after the file was opened
        write_run(p, before_zero, META, ATT)
    assert os.listdir(tmp_path) == []  # neither the file nor its temporary
    write_run(p, result, META)
    assert os.listdir(tmp_path) == ["run.mcap"]
    assert oct(p.stat().st_mode & 0o777) == oct(0o644)


def test_truncated_file_is_not_readable_as_complete(tmp_path, result):
    p = tmp_path / "run.mcap"
    write_run(p, result, META)
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(Exception):
        read_run_metadata(cut)
    assert math.isfinite(read_run(p).t[-1])
