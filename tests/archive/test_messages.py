"""The message records assembled in C (archive/messages.c) against the Python fallback.

Both must give the same bytes for every layout a run file can have (scalars, vectors,
names that need escaping, NaN and infinities as null, one row or many chunks), a whole
run file must come out byte-identical with the library and without it, and text that
does not hold the values the layout needs is refused by both.
"""

import numpy as np
import orjson
import pytest

from taylor_npc.archive import messages
from taylor_npc.archive.mcapfile import message_records
from taylor_npc.archive.runs import _signals, read_run, write_run
from taylor_npc.common.records import RunResult

pytestmark = pytest.mark.skipif(messages.library() is None,
                                reason="the extension taylor_npc.archive._messages is not built")

def values_of(matrix: np.ndarray) -> bytes:
    return orjson.dumps(np.ascontiguousarray(matrix, dtype=np.float64).ravel(),
                        option=orjson.OPT_SERIALIZE_NUMPY)

FRAGMENTS = [b'{"t":', b',"plant":{"q1":', b',"q%d":[', b",", b']},"e":', b"}"]

@pytest.mark.parametrize("rows", [1, 2, 201, 5000])
def test_c_and_python_write_the_same_records(rows, rng):
    m = rng.standard_normal((rows, 5)) * 10.0 ** rng.integers(-300, 300, (rows, 5))
    m[rng.random(m.shape) < 0.05] = np.nan
    m[0, 1], m[-1, 4] = np.inf, -0.0
    times = np.arange(rows, dtype=np.uint64) * 1_000_000
    c = messages.c_json_messages(messages.library(), values_of(m), rows, FRAGMENTS, times)
    py = messages.python_json_messages(values_of(m), rows, FRAGMENTS, times)
    assert bytes(c.blob) == bytes(py.blob)
    assert np.array_equal(c.ends, py.ends)
    # and both are what message_records makes of the messages written out one by one
    data = [b'{"t":%b,"plant":{"q1":%b,"q%%d":[%b,%b]},"e":%b}'
            % tuple(orjson.dumps(v) for v in row.tolist()) for row in m]
    ref = message_records(times, data)
    assert bytes(c.blob) == bytes(ref.blob) and np.array_equal(c.ends, ref.ends)

@pytest.mark.parametrize("values", [b"[1,2,3,4]", b"[1,2,3,4,5,6,7]", b"[1,,3,4,5,6]",
                                    b"[1,2,3,4,5,6,]", b"[,1,2,3,4,5]"])
def test_values_that_do_not_fill_the_layout_are_refused(values):
    frags = [b"{", b",", b",", b"}"]  # three values per row, two rows
    times = np.zeros(2, dtype=np.uint64)
    with pytest.raises(ValueError):
        messages.c_json_messages(messages.library(), values, 2, frags, times)
    with pytest.raises(ValueError):
        messages.python_json_messages(values, 2, frags, times)

def run_result(n, rng):
    t = np.arange(n) * 1e-3
    return RunResult(t, {"plant.q1": np.sin(t), "plant.q\"2": rng.standard_normal(n),
                         "controller.tau": rng.standard_normal((n, 2)) * 1e3,
                         "e_r": np.where(rng.random(n) < 0.1, np.nan, np.exp(-t) * 1e-300),
                         "x.y": np.full(n, np.inf)})

@pytest.mark.parametrize("n", [1, 201, 20001])
def test_a_run_file_is_the_same_with_the_library_and_without(tmp_path, monkeypatch, rng, n):
    result = run_result(n, rng)
    meta = {"run": {"id": "r", "status": "ok"}}
    att = {"s.yaml": ("application/yaml", b"study: s\n")}
    write_run(tmp_path / "c.mcap", result, meta, att)
    monkeypatch.setenv(messages.LIBRARY_ENV, str(tmp_path / "missing.so"))
    assert messages.library() is None
    write_run(tmp_path / "py.mcap", result, meta, att)
    assert (tmp_path / "c.mcap").read_bytes() == (tmp_path / "py.mcap").read_bytes()
    back = read_run(tmp_path / "c.mcap")
    for k, v in result.signals.items():
        np.testing.assert_array_equal(back.signals[k], np.where(np.isfinite(v), v, np.nan))

def test_the_fragments_of_a_layout_are_its_messages_json(rng):
    """What orjson and the fragments make parses back to every sample's value."""
    result = run_result(7, rng)
    _schema, times, recs = _signals(result)
    assert np.array_equal(times, np.round(result.t * 1e9).astype(np.uint64))
    starts = np.concatenate(([0], recs.ends[:-1])).astype(int)
    for i, (a, b) in enumerate(zip(starts, recs.ends.astype(int))):
        msg = orjson.loads(bytes(recs.blob[a + 31:b]))
        assert msg["t"] == result.t[i] and msg["plant"]["q1"] == result.signals["plant.q1"][i]
        assert msg["plant"]['q"2'] == result.signals['plant.q"2'][i]
        assert msg["controller"]["tau"] == result.signals["controller.tau"][i].tolist()
        assert msg["x"]["y"] is None
    assert len(recs.blob) == int(recs.ends[-1])
