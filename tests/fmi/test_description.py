"""fmi/description.py: an FMU's model description, read once per file version."""

from __future__ import annotations

import os
import zipfile

from taylor_npc.fmi import description

ZipFile = zipfile.ZipFile  # the test counts the module's own openings


def _fmu(path, xml: bytes, mtime_ns: int) -> None:
    with ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", xml)
        z.writestr("binaries/readme.txt", "not a binary")
    os.utime(path, ns=(mtime_ns, mtime_ns))


def test_the_model_description_is_read_once_per_version_of_the_file(tmp_path, monkeypatch):
    p = tmp_path / "M.fmu"
    _fmu(p, b"<fmiModelDescription one/>", 1_000_000_000_000)
    opened = []
    monkeypatch.setattr(description.zipfile, "ZipFile",
                        lambda f, *a: opened.append(f) or ZipFile(f, *a))
    assert description.fmu_model_description(p) == b"<fmiModelDescription one/>"
    assert description.fmu_model_description(p) == b"<fmiModelDescription one/>"
    assert len(opened) == 1
    # Rebuilt (another size, another modification time): read again.
    _fmu(p, b"<fmiModelDescription second/>", 2_000_000_000_000)
    assert description.fmu_model_description(p) == b"<fmiModelDescription second/>"
    # Same size, another modification time: read again too.
    _fmu(p, b"<fmiModelDescription third!/>", 3_000_000_000_000)
    assert description.fmu_model_description(p) == b"<fmiModelDescription third!/>"
    assert len(opened) == 3
