"""One MCAP file per run: writer and reader.

Layout of a run file
--------------------
Channels
    JSON messages with a JSON schema, one channel per signal prefix: ``"plant.q1"`` goes
    to topic ``/plant`` as field ``q1``, a name without a dot to ``/signals``. Every
    message carries ``t`` (s) and one field per signal (a number, or a list of numbers
    for a vector signal); log and publish time are the simulated time in nanoseconds.
    Non-finite values, which JSON cannot hold, are written as ``null`` and read as NaN.
Metadata records (MCAP metadata: string to string; structured values are JSON)
    ``study``: name, file, file_sha256, description.
    ``run``: id, status (``ok`` or ``failed``), error, seed, parameters, labels,
    metrics, timings, info.
    ``provenance``: fmu_sha256, packages (versions), python, platform.
Attachments
    The study file, and ``<instance>/modelDescription.xml`` of each FMU.

A file is written under a temporary name in the same folder, flushed to disk and then
renamed, so a file under its final name is always complete.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from .backends import RunResult, unjson_float

__all__ = [
    "ArchivedRun",
    "write_run",
    "read_run",
    "read_run_metadata",
    "package_versions",
    "is_temporary",
]

TMP_PREFIX = ".tmp-"
DEFAULT_TOPIC = "/signals"
_PACKAGES = ("taylor-npc", "numpy", "scipy", "mcap", "jsonschema", "dask", "distributed",
             "fmpy", "pythonfmu")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a result depends on."""
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def provenance(fmu_hashes: Mapping[str, str]) -> dict[str, str]:
    """The ``provenance`` metadata record."""
    return {
        "fmu_sha256": json.dumps(dict(fmu_hashes), sort_keys=True),
        "packages": json.dumps(package_versions(), sort_keys=True),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
    }


def is_temporary(path: Path) -> bool:
    """True for the temporary name of a file still being written."""
    return path.name.startswith(TMP_PREFIX)


def _split(name: str) -> tuple[str, str]:
    topic, dot, field = name.partition(".")
    return ("/" + topic, field) if dot else (DEFAULT_TOPIC, name)


def _json_number_column(a: np.ndarray) -> list[str]:
    """Each sample as JSON text; repr of a float round-trips exactly."""
    if a.ndim == 1:
        if np.isfinite(a).all():
            return [repr(v) for v in a.tolist()]
        return [repr(v) if math.isfinite(v) else "null" for v in a.tolist()]
    return [
        "[" + ",".join(repr(v) if math.isfinite(v) else "null" for v in row) + "]"
        for row in a.tolist()
    ]


def _channel_schema(topic: str, fields: Mapping[str, np.ndarray]) -> dict[str, Any]:
    props: dict[str, Any] = {"t": {"type": "number", "description": "simulated time, s"}}
    for f, a in fields.items():
        if a.ndim == 1:
            props[f] = {"type": ["number", "null"]}
        else:
            props[f] = {"type": "array", "items": {"type": ["number", "null"]},
                        "minItems": a.shape[1], "maxItems": a.shape[1]}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": topic.lstrip("/"),
        "type": "object",
        "properties": props,
        "required": list(props),
    }


def write_run(
    path: str | Path,
    result: RunResult | None,
    metadata: Mapping[str, Mapping[str, str]],
    attachments: Mapping[str, tuple[str, bytes]] | None = None,
) -> float:
    """Write one run's MCAP file atomically.

    Parameters
    ----------
    path : str or Path
        Final name of the file; it appears only once complete.
    result : RunResult or None
        The signals; None for a run that recorded nothing.
    metadata : mapping of str to mapping of str to str
        Metadata records by name (``study``, ``run``, ``provenance``).
    attachments : mapping of str to (media type, bytes), optional

    Returns
    -------
    float
        Wall time spent, in seconds.
    """
    import time

    t_start = time.perf_counter()
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="taylor-npc")
            if result is not None and result.t.size:
                _write_signals(w, result)
            for name, rec in metadata.items():
                w.add_metadata(name, {k: str(v) for k, v in rec.items()})
            for name, (media_type, data) in (attachments or {}).items():
                w.add_attachment(0, 0, name, media_type, bytes(data))
            w.finish()
            f.flush()
            os.fchmod(f.fileno(), 0o644)  # mkstemp makes it private
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return time.perf_counter() - t_start


def _write_signals(w: Writer, result: RunResult) -> None:
    channels: dict[str, dict[str, np.ndarray]] = {}
    for name, a in result.signals.items():
        topic, field = _split(name)
        channels.setdefault(topic, {})[field] = a
    ns = np.round(result.t * 1e9).astype(np.int64)
    if (ns < 0).any():
        raise ValueError("MCAP log times are unsigned: simulated time must be >= 0")
    t_text = _json_number_column(result.t)
    for topic, fields in channels.items():
        schema = _channel_schema(topic, fields)
        sid = w.register_schema(topic.lstrip("/"), "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel(topic, "json", sid)
        names = list(fields)
        cols = [t_text] + [_json_number_column(fields[n]) for n in names]
        template = "{" + ",".join(f"{json.dumps(k)}:%s" for k in ["t"] + names) + "}"
        for i, row in enumerate(zip(*cols)):
            stamp = int(ns[i])
            w.add_message(cid, log_time=stamp, publish_time=stamp, sequence=i,
                          data=(template % row).encode())


@dataclass
class ArchivedRun:
    """A run read back from its MCAP file.

    Attributes
    ----------
    t : ndarray
        Simulated time, s.
    signals : dict of str to ndarray
        Under the names they were written with.
    metadata : dict of str to dict of str to str
        Every metadata record, as stored.
    attachments : dict of str to (media type, bytes)
    schemas : dict of str to dict
        The JSON schema of each topic.
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, tuple[str, bytes]]
    schemas: dict[str, dict[str, Any]]

    @property
    def run(self) -> dict[str, Any]:
        """The ``run`` record with its JSON fields decoded."""
        return decode_run_record(self.metadata.get("run", {}))


_JSON_FIELDS = ("parameters", "labels", "metrics", "timings", "info")


def decode_run_record(rec: Mapping[str, str]) -> dict[str, Any]:
    """``run`` metadata with its JSON-valued fields decoded."""
    out: dict[str, Any] = dict(rec)
    for k in _JSON_FIELDS:
        if k in out:
            out[k] = json.loads(out[k])
    for k in ("parameters", "metrics"):
        if isinstance(out.get(k), dict):
            out[k] = {n: unjson_float(v) for n, v in out[k].items()}
    if "seed" in out:
        out["seed"] = int(out["seed"])
    return out


def _null_to_nan(v: Any) -> Any:
    if v is None:
        return math.nan
    if isinstance(v, list):
        return [math.nan if x is None else x for x in v]
    return v


def read_run(path: str | Path) -> ArchivedRun:
    """Read a run file: signals as numpy arrays, metadata, attachments.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ArchivedRun
    """
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {}
        if summary is not None:
            for ch in summary.channels.values():
                schemas[ch.topic] = json.loads(summary.schemas[ch.schema_id].data)
        rows: dict[str, dict[str, list[Any]]] = {}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            obj = json.loads(message.data)
            cols = rows.setdefault(channel.topic, {})
            for k, v in obj.items():
                cols.setdefault(k, []).append(_null_to_nan(v))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, bytes(a.data)) for a in reader.iter_attachments()}
    t = np.zeros(0)
    signals: dict[str, np.ndarray] = {}
    for topic, cols in rows.items():
        t_topic = np.asarray(cols.pop("t"), dtype=float)
        if not t.size:
            t = t_topic
        elif t_topic.shape != t.shape or not np.array_equal(t_topic, t):
            raise ValueError(f"{path}: topic {topic} has its own time base")
        for k, v in cols.items():
            name = k if topic == DEFAULT_TOPIC else topic.lstrip("/") + "." + k
            signals[name] = np.asarray(v, dtype=float)
    return ArchivedRun(t, signals, metadata, attachments, schemas)


def read_run_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Only the metadata records of a run file (fast: read through the summary index).

    Raises
    ------
    Exception
        From the mcap reader, if the file is not a complete MCAP file.
    """
    with open(path, "rb") as f:
        reader = make_reader(f)
        if reader.get_summary() is None:
            raise ValueError(f"{path}: no summary section (incomplete file)")
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
