"""Byte-reproducible FMU files: content GUID, fixed zip timestamps, order and modes.

Two builds from the same sources and the same environment write the same bytes, so the
FMU's SHA-256 (which the study runner puts into every run id) changes only when what the
FMU computes may have changed, and a second ``make demo`` finds every run archived.

What a stock pythonfmu build varies and how :func:`write_fmu` fixes it:

* ``guid`` (``uuid1()``, i.e. time and MAC address): replaced by :func:`content_guid`, a
  UUID made of the SHA-256 of the model description written with an empty GUID plus
  every other file of the FMU (name and bytes, in archive order). Any change of a source,
  a binary or a declaration changes the GUID; nothing else does.
* ``generationDateAndTime`` (the build's wall clock): removed (the attribute is optional,
  FMI 2.0 section 2.2.1).
* zip members: written in sorted order (``modelDescription.xml`` first), each dated
  1980-01-01 00:00:00 (the zip format's epoch), mode 0644 (0755 for ``binaries/``),
  deflated at a fixed level.

The native twins (:mod:`taylor_npc.fmi.native`) are written by :func:`write_fmu` too,
with :func:`with_documentation`; their GUID is compiled into their binaries, so the
build passes it (the content GUID of the members as built with an empty GUID).
"""
from __future__ import annotations

import ast
import hashlib
import re
import uuid
import zipfile
import zlib
from pathlib import Path
from typing import Mapping, Optional, Tuple

__all__ = ["ZIP_DATE", "adapter_root", "adapter_summary", "content_guid", "finish_fmu",
           "fmu_entries", "normalise_model_description", "with_documentation", "write_fmu"]

#: Timestamp of every member: the earliest date a zip file can carry.
ZIP_DATE: Tuple[int, int, int, int, int, int] = (1980, 1, 1, 0, 0, 0)
MODEL_DESCRIPTION = "modelDescription.xml"
#: zlib's default level: 9 took three times the CPU (9 s against 3 s for a 64 MB
#: self-contained FMU, 70 % of its build) for a file 0.7 % smaller.
_COMPRESS_LEVEL = 6

#: Members at least this large have their deflate stream kept by content (below).
_KEEP_FROM = 64 << 10
#: Compressed bytes kept per process at most.
_KEEP_AT_MOST = 512 << 20
#: Deflate stream by SHA-256 of a member's bytes: the nine self-contained FMUs of a build
#: bundle the same libpython, standard library and numpy (about 60 MB each), and zlib
#: took 2.7 s of each 9 s build compressing them again. The stream of the same bytes at
#: the same level is the same, so the FMU's bytes are those of compressing afresh.
_DEFLATED: dict = {}


class _Replay:
    """A compressor that gives back a deflate stream made before: what
    ``zipfile.ZipFile.writestr`` writes is the stream of one ``compress(data)`` and
    ``flush()`` (its CRC and sizes it computes itself from ``data``)."""

    def __init__(self, stream: bytes) -> None:
        self.stream = stream

    def compress(self, data: bytes) -> bytes:
        return b""

    def flush(self) -> bytes:
        return self.stream


def _deflated(data: bytes) -> Optional[bytes]:
    """The raw deflate stream of ``data`` at :data:`_COMPRESS_LEVEL`, kept for a later
    member with the same bytes; ``None`` for a small member (zipfile compresses it)."""
    if len(data) < _KEEP_FROM:
        return None
    key = hashlib.sha256(data).digest()
    stream = _DEFLATED.get(key)
    if stream is None:
        c = zlib.compressobj(_COMPRESS_LEVEL, zlib.DEFLATED, -15)  # zipfile's own settings
        stream = c.compress(data) + c.flush()
        if sum(map(len, _DEFLATED.values())) + len(stream) <= _KEEP_AT_MOST:
            _DEFLATED[key] = stream
    return stream


def _write_member(out: zipfile.ZipFile, info: zipfile.ZipInfo, data: bytes) -> None:
    """``out.writestr(info, data)`` at :data:`_COMPRESS_LEVEL`, with the deflate stream
    of a large member taken from :func:`_deflated` (the same bytes either way:
    tests/fmi/test_fmu_trust.py)."""
    if hasattr(info, "compress_level"):  # what writestr(compresslevel=) sets (3.13+)
        info.compress_level = _COMPRESS_LEVEL
    else:
        info._compresslevel = _COMPRESS_LEVEL
    info.file_size = len(data)  # as writestr: decides zip64 at open
    stream = _deflated(data)
    with out.open(info, "w") as dest:
        if stream is not None and hasattr(dest, "_compressor"):
            dest._compressor = _Replay(stream)
        dest.write(data)


_GUID = re.compile(rb'(<fmiModelDescription\b[^>]*?\sguid=")([^"]*)(")', re.S)
_DATE = re.compile(rb'\s+generationDateAndTime="[^"]*"')


def normalise_model_description(xml: bytes, guid: str = "") -> bytes:
    """``xml`` without ``generationDateAndTime`` and with ``guid`` as its GUID.

    Parameters
    ----------
    xml : bytes
        A ``modelDescription.xml``.
    guid : str
        The GUID to write (empty: the form hashed by :func:`content_guid`).

    Raises
    ------
    ValueError
        If ``xml`` has no ``fmiModelDescription`` element with a ``guid`` attribute.
    """
    xml = _DATE.sub(b"", xml, count=1)
    xml, n = _GUID.subn(lambda m: m.group(1) + guid.encode("ascii") + m.group(3), xml,
                        count=1)
    if n != 1:
        raise ValueError("modelDescription.xml: no fmiModelDescription element with a "
                         "guid attribute")
    return xml


def content_guid(entries: Mapping[str, bytes]) -> str:
    """The GUID of an FMU whose members are ``entries`` (arcname -> bytes).

    A UUID (version 5 layout) of the SHA-256 over the model description written with an
    empty GUID and every other member, sorted by name; see the module docstring.
    """
    digest = hashlib.sha256()
    for name in sorted(entries):
        data = entries[name]
        if name == MODEL_DESCRIPTION:
            data = normalise_model_description(data)
        digest.update(name.encode("utf-8") + b"\0")
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    return f"{{{uuid.UUID(bytes=digest.digest()[:16], version=5)}}}"


def _order(name: str) -> Tuple[int, str]:
    return (0 if name == MODEL_DESCRIPTION else 1, name)


def write_fmu(target: Path, entries: Mapping[str, bytes],
              executable: Optional[set] = None, guid: Optional[str] = None) -> Path:
    """Write the FMU ``target`` from ``entries`` (arcname -> bytes), reproducibly.

    Parameters
    ----------
    target : pathlib.Path
        The ``.fmu`` file to write (its folder is created).
    entries : mapping of str to bytes
        Every member; must hold ``modelDescription.xml``. Its GUID is replaced by
        ``guid`` and its ``generationDateAndTime`` removed.
    executable : set of str, optional
        Members stored with mode 0755; default: everything under ``binaries/``.
    guid : str, optional
        The GUID; default :func:`content_guid` of ``entries``. A native FMU compiles its
        GUID into its binaries, so it passes the content GUID of its members as built
        with an empty GUID (:func:`taylor_npc.fmi.native.build_native`).

    Returns
    -------
    pathlib.Path
        ``target``.
    """
    if MODEL_DESCRIPTION not in entries:
        raise ValueError(f"{target}: no {MODEL_DESCRIPTION} among the FMU's files")
    entries = dict(entries)
    entries[MODEL_DESCRIPTION] = normalise_model_description(
        entries[MODEL_DESCRIPTION], content_guid(entries) if guid is None else guid)
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    with zipfile.ZipFile(partial, "w") as out:
        for name in sorted(entries, key=_order):
            info = zipfile.ZipInfo(name, ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3  # Unix: the mode below is meaningful
            is_exec = name in executable if executable is not None \
                else name.startswith("binaries/")
            info.external_attr = (0o100755 if is_exec else 0o100644) << 16
            _write_member(out, info, entries[name])
    partial.replace(target)  # a reader never sees a half-written FMU
    return target


def fmu_entries(path: Path) -> dict:
    """Every file member of the FMU ``path``: arcname -> bytes (folders skipped)."""
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist() if not i.is_dir()}


def adapter_root() -> Path:
    """The folder holding the adapters ``fmu_src/`` and ``plants/``.

    In an installed wheel: the package data ``taylor_npc/fmi/adapters/`` (``setup.py``);
    in a source checkout (editable install, ``build_fmu.py``): the repository, which holds
    the one copy of the adapters.
    """
    packaged = Path(__file__).resolve().parent / "adapters"
    if (packaged / "fmu_src").is_dir() and (packaged / "plants").is_dir():
        return packaged
    return Path(__file__).resolve().parents[3]


def adapter_summary(script: Path) -> str:
    """The adapter module's docstring (what the FMU computes, with equation numbers)."""
    return ast.get_docstring(ast.parse(Path(script).read_text(encoding="utf-8"))) or ""


def with_documentation(entries: Mapping[str, bytes], summary: str = "") -> dict:
    """``entries`` with any ``documentation/`` replaced by ``documentation/index.html``
    generated from the model description and ``summary``
    (:func:`taylor_npc.fmi.documentation.documentation_html`)."""
    from .documentation import documentation_html

    out = {n: d for n, d in entries.items() if not n.startswith("documentation/")}
    out["documentation/index.html"] = documentation_html(
        normalise_model_description(out[MODEL_DESCRIPTION]), summary)
    return out


def finish_fmu(entries: Mapping[str, bytes], target: Path, summary: str = "") -> Path:
    """Write the product's FMU ``target`` from its members ``entries`` (arcname -> bytes).

    The one place the final zip of every pythonfmu FMU is written: its generated
    documentation (:func:`with_documentation`), written reproducibly (:func:`write_fmu`).
    """
    return write_fmu(target, with_documentation(entries, summary))
