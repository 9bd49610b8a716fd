"""One MCAP file per run: writer and reader.

Layout of a run file
--------------------
Channel ``/signals``
    JSON messages with a JSON schema (``taylor_npc.Signals``), one per sample: ``t``
    (s) and every signal, those of a block nested under its name, so ``"plant.q1"`` is
    the field ``plant.q1`` that Foxglove plots as ``/signals.plant.q1``. A value is a
    number, or a list of numbers for a vector signal; log and publish time are the
    simulated time in nanoseconds. One message per sample (not per block); the
    messages are formatted and assembled in bulk (:mod:`taylor_npc.archive.mcapfile`),
    with no Python per message. Non-finite values, which JSON cannot hold, are written
    as ``null`` and read back as NaN.
Metadata records (MCAP metadata: string to string; structured values are JSON)
    ``study``: name, file, file_sha256, description.
    ``run``: id, status (``ok`` or ``failed``), error, seed, parameters, labels,
    metrics, metric_specs (the definitions they were computed with), timings, info.
    ``provenance``: fmu_sha256 and fmu_files (the FMUs the run loaded, by instance),
    system_file (path and SHA-256), packages (versions), python, platform (of the
    process that ran it).
Attachments
    The study file, the system file (``system/<name>``; ``system/identity.json`` for a
    system without a file), and ``<instance>/modelDescription.xml`` of each FMU the run
    loaded.

A file is written under a temporary name in the same folder and then renamed, so a
file under its final name is always complete.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import platform
import sys
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import orjson
from mcap.reader import make_reader

from ..common.files import open_regular, read_regular
from ..common.records import RunResult, unjson_float
from .mcapfile import MessageRecords, write_mcap
from .messages import json_messages

__all__ = [
    "ArchivedRun",
    "read_index",
    "write_run",
    "read_run",
    "read_run_metadata",
    "package_versions",
    "provenance",
    "machine_provenance",
    "is_temporary",
]

TMP_PREFIX = ".tmp-"
TOPIC = "/signals"
_PACKAGES = ("taylor-npc", "numpy", "scipy", "mcap", "jsonschema", "dask", "distributed",
             "fmpy", "pythonfmu")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a result depends on."""
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = _version(importlib_metadata.distribution(name))
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _version(dist: importlib_metadata.Distribution) -> str:
    """``dist.version``: the ``Version`` field of its metadata's header, found there
    without parsing the whole file as an e-mail message (which ``dist.version`` does;
    numpy's and scipy's carry their READMEs: 7 of the 10 ms the nine lookups took)."""
    text = dist.read_text("METADATA") or dist.read_text("PKG-INFO") or ""
    for line in text.splitlines():
        if not line:
            break  # the end of the header
        if line.startswith("Version:"):
            return line[len("Version:"):].strip()
    return dist.version


def provenance(fmu_hashes: Mapping[str, str], fmu_files: Mapping[str, str] | None = None,
               system_file: Mapping[str, str] | None = None) -> dict[str, str]:
    """The ``provenance`` metadata record: what ran, and on what software.

    Parameters
    ----------
    fmu_hashes : mapping of str to str
        SHA-256 of each FMU the run loaded, by instance name.
    fmu_files : mapping of str to str, optional
        The path each of those FMUs was loaded from, by instance name.
    system_file : mapping of str to str, optional
        ``{"path": ..., "sha256": ...}`` of the system file the run was read from.

    Returns
    -------
    dict of str to str
        ``fmu_sha256``, ``fmu_files`` and ``system_file`` (JSON) when given, and the
        machine's part (:func:`machine_provenance`), taken in the calling process: call
        it where the run executes.
    """
    out = {"fmu_sha256": json.dumps(dict(fmu_hashes), sort_keys=True)}
    if fmu_files is not None:
        out["fmu_files"] = json.dumps(dict(fmu_files), sort_keys=True)
    if system_file is not None:
        out["system_file"] = json.dumps(dict(system_file), sort_keys=True)
    return {**out, **machine_provenance()}


def machine_provenance() -> dict[str, str]:
    """``packages`` (versions, JSON), ``python`` and ``platform`` of this process."""
    return {
        "packages": json.dumps(package_versions(), sort_keys=True),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
    }


def is_temporary(path: Path) -> bool:
    """True for the temporary name of a file still being written."""
    return path.name.startswith(TMP_PREFIX)


def _split(name: str) -> tuple[str | None, str]:
    block, dot, field = name.partition(".")
    return (block, field) if dot else (None, name)


_NULL_NOTE = "null where the value is NaN or infinite"


def _field_schema(a: np.ndarray) -> dict[str, Any]:
    # A plain "number" type (not ["number", "null"]): viewers that derive plot fields
    # from the schema take one type per field. Non-finite samples, which only failed
    # runs have, are null and noted in the description.
    if a.ndim == 1:
        return {"type": "number", "description": _NULL_NOTE}
    return {"type": "array", "items": {"type": "number"}, "description": _NULL_NOTE,
            "minItems": a.shape[1], "maxItems": a.shape[1]}


def _layout(signals: Mapping[str, np.ndarray]) -> dict[str | None, dict[str, np.ndarray]]:
    """Signals grouped by block (None: names without a block), in first-seen order."""
    blocks: dict[str | None, dict[str, np.ndarray]] = {}
    for name, a in signals.items():
        block, field = _split(name)
        blocks.setdefault(block, {})[field] = a
    return blocks


def _signals_schema(blocks: Mapping[str | None, Mapping[str, np.ndarray]]) -> dict[str, Any]:
    props: dict[str, Any] = {"t": {"type": "number", "description": "simulated time, s"}}
    for block, fields in blocks.items():
        if block is None:
            props.update({f: _field_schema(a) for f, a in fields.items()})
        else:
            props[block] = {"type": "object",
                            "properties": {f: _field_schema(a) for f, a in fields.items()},
                            "required": list(fields), "additionalProperties": False}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "taylor_npc.Signals",
        "description": "One sample of every recorded signal; blocks are nested objects",
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


_TEMPORARIES = itertools.count()


def _temporary(path: str) -> tuple[int, str]:
    """A new file beside ``path`` under a temporary name (:data:`TMP_PREFIX`), open for
    writing, private until written: ``.tmp-<name>.<pid>-<n>``, made with ``O_EXCL`` like
    ``tempfile.mkstemp`` (a name left by a killed process with this pid is skipped),
    without its random names (about 35 µs of a short run's write)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        folder, name = os.path.split(path)
        tmp = os.path.join(folder or ".", f"{TMP_PREFIX}{name}.{os.getpid()}-{next(_TEMPORARIES)}")
        try:
            return os.open(tmp, flags, 0o600), tmp
        except FileExistsError:
            continue


def write_run(
    path: str | Path,
    result: RunResult | None,
    metadata: Mapping[str, Mapping[str, str]],
    attachments: Mapping[str, tuple[str, bytes]] | None = None,
    fsync: bool = False,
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
    fsync : bool
        Flush the file to the disk before the rename. A killed process (kill -9)
        loses nothing that was written either way, since the data is in the kernel's
        page cache; only an operating-system crash or power loss can, and then the
        runner's check on restart (a complete MCAP summary) rejects the damaged file.
        Off by default: on this machine it takes a third of the write time.

    Returns
    -------
    float
        Wall time spent, in seconds.

    Notes
    -----
    The file is written under a temporary name in the destination folder and renamed
    to ``path`` (atomic on POSIX) only after the writer finished.
    """
    import time

    t_start = time.perf_counter()
    path = os.fspath(path)
    fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            schema, log_times, messages = (_signals(result) if result is not None
                                           and result.t.size else (None, [], []))
            write_mcap(f, schema, TOPIC, "json", log_times, messages,
                       {name: {k: str(v) for k, v in rec.items()} for name, rec in metadata.items()},
                       attachments or {}, library="taylor-npc")
            f.flush()
            os.fchmod(f.fileno(), 0o644)  # as any file the user writes, whatever the umask
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return time.perf_counter() - t_start


def _signals(result: RunResult) -> tuple[tuple[str, str, bytes], np.ndarray, MessageRecords]:
    """The schema, log times and Message records of a run's samples.

    Every value is formatted by orjson in one call over the matrix of all signals
    (shortest round-trip repr of each double, so exact; ``null`` for NaN and +-inf),
    and the messages are that text with the JSON between the values (the fragments of
    the signals' layout) put in, by :func:`taylor_npc.archive.messages.json_messages`.
    """
    ns = np.round(result.t * 1e9).astype(np.int64)
    if (ns < 0).any():
        raise ValueError("MCAP log times are unsigned: simulated time must be >= 0")
    n = len(ns)
    blocks = _layout(result.signals)
    shape = tuple((b, tuple((f, a.shape[1:]) for f, a in fields.items()))
                  for b, fields in blocks.items())
    cached = _TEMPLATES.get(shape)
    if cached is None:
        if len(_TEMPLATES) > 64:
            _TEMPLATES.clear()
        cached = _TEMPLATES[shape] = _template(blocks)
    schema, fragments = cached
    columns = [result.t.reshape(n, 1)]
    for fields in blocks.values():
        columns += [np.asarray(a, dtype=np.float64).reshape(n, -1) for a in fields.values()]
    flat = np.ascontiguousarray(np.hstack(columns), dtype=np.float64).ravel()  # row by row
    values = orjson.dumps(flat, option=orjson.OPT_SERIALIZE_NUMPY)
    times = ns.astype(np.uint64)
    return schema, times, json_messages(values, n, fragments, times)


#: (schema record, message fragments) by the layout of the signals (names and widths):
#: every run of a study has the same
_TEMPLATES: dict[tuple, tuple[tuple[str, str, bytes], list[bytes]]] = {}


#: where a value goes in a message's text: json.dumps writes a NUL in a name as \u0000
_VALUE = "\0"


def _template(blocks: Mapping[str | None, Mapping[str, np.ndarray]]
              ) -> tuple[tuple[str, str, bytes], list[bytes]]:
    """The schema record and the fragments of one message: the JSON before each value
    and, last, after the last one (see :func:`_signals`)."""
    schema = _signals_schema(blocks)

    def key(name: str) -> str:
        return json.dumps(name) + ":"

    def slot(a: np.ndarray) -> str:
        return _VALUE if a.ndim == 1 else "[" + ",".join([_VALUE] * a.shape[1]) + "]"

    parts = ['"t":' + _VALUE]
    for block, fields in blocks.items():
        inner = [key(f) + slot(a) for f, a in fields.items()]
        parts += inner if block is None else [key(block) + "{" + ",".join(inner) + "}"]
    fragments = [x.encode() for x in ("{" + ",".join(parts) + "}").split(_VALUE)]
    return (schema["title"], "jsonschema", json.dumps(schema).encode()), fragments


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
        Signals under the names they were written with (``"plant.q1"``).
    """
    with open_regular(path) as f:  # a FIFO or a device is refused, not waited on
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {}
        if summary is not None:
            for ch in summary.channels.values():
                schemas[ch.topic] = json.loads(summary.schemas[ch.schema_id].data)
        cols: dict[str, list[Any]] = {}
        for _schema, channel, message in reader.iter_messages(topics=[TOPIC]):
            for k, v in orjson.loads(message.data).items():
                if isinstance(v, dict):
                    for f, x in v.items():
                        cols.setdefault(f"{k}.{f}", []).append(_null_to_nan(x))
                else:
                    cols.setdefault(k, []).append(_null_to_nan(v))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, bytes(a.data)) for a in reader.iter_attachments()}
    t = np.asarray(cols.pop("t", []), dtype=float)
    signals = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    return ArchivedRun(t, signals, metadata, attachments, schemas)


def read_run_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Only the metadata records of a run file (fast: read through the summary index).

    Raises
    ------
    Exception
        From the mcap reader, if the file is not a complete MCAP file.
    """
    with open_regular(path) as f:  # a FIFO or a device is refused, not waited on
        reader = make_reader(f)
        if reader.get_summary() is None:
            raise ValueError(f"{path}: no summary section (incomplete file)")
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def read_index(out_dir: str | Path) -> dict[str, Any]:
    """The study index of an output folder (``manifest.json``), values decoded.

    Parameters
    ----------
    out_dir : str or Path
        A folder written by ``taylor-npc run``.

    Returns
    -------
    dict
        Keys ``study``, ``description``, ``study_file``, ``study_sha256``, ``system``,
        ``fmu_sha256``, ``metrics`` (the study's metric definitions), ``counts`` and
        ``runs``: one entry per planned run in design order with ``id``, ``status``,
        ``error``, ``seed``, ``labels``, ``parameters`` (what the study set),
        ``metrics``, ``timings`` and ``file`` (relative to ``out_dir``; read it with
        :func:`read_run`). Non-finite metric values come back as floats.
    """
    manifest = json.loads(read_regular(Path(out_dir) / "manifest.json").decode("utf-8"))
    for r in manifest.get("runs", []):
        for k in ("metrics", "parameters", "timings"):
            r[k] = {n: unjson_float(v) for n, v in r.get(k, {}).items()}
    return manifest
