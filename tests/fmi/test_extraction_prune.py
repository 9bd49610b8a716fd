"""The FMU extraction cache keeps what is in use and forgets what no FMU file can ask
for any more (``taylor_npc.fmi.extraction``): a rebuilt or deleted FMU's folder goes once
nobody has used it for an hour; kill -9, damage and full disks are in
tests/hostile/test_faults.py."""
import os
import tempfile
import time
import zipfile

import pytest

from taylor_npc.fmi import extraction


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private ``$TMPDIR`` and a process that has not used the cache yet."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(extraction, "_UNZIPPED", {})
    monkeypatch.setattr(extraction, "_CLEANED", set())
    monkeypatch.setattr(extraction, "_TOUCHED", {})
    return extraction.cache_root()


def fmu(path, text):
    """A zip with a model description and one binary: all that extraction reads."""
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", "<fmiModelDescription/>")
        zf.writestr("binaries/linux64/M.so", text * 1000)
    return path


def age(folder, seconds):
    """Pretend nobody has touched ``folder``'s marker for ``seconds``."""
    then = time.time() - seconds
    os.utime(folder / extraction.MARKER, (then, then))


def new_process():
    """What a later process knows of the cache: nothing."""
    extraction._UNZIPPED.clear()
    extraction._CLEANED.clear()
    extraction._TOUCHED.clear()


def test_a_rebuilt_or_deleted_fmus_folder_goes_once_unused_for_an_hour(tmp_path, cache):
    a, b, c = (fmu(tmp_path / f"{n}.fmu", n) for n in "abc")
    old_a, old_b, old_c = (extraction.extracted_folder(p) for p in (a, b, c))
    fmu(a, "A")  # rebuilt: other bytes, another mtime
    os.utime(a, ns=(os.stat(a).st_mtime_ns + 10**9,) * 2)
    b.unlink()  # deleted
    for folder in (old_a, old_b, old_c):
        age(cache / folder, 2 * extraction._STALE_S)
    new_process()
    new_a = extraction.extracted_folder(a)
    assert new_a != old_a and extraction.verify(new_a)
    assert sorted(p.name for p in cache.iterdir()) == sorted(
        os.path.basename(f) for f in (new_a, old_c))  # c's FMU is unchanged: kept
    assert (cache / old_c / "binaries/linux64/M.so").read_bytes() == b"c" * 1000


def test_a_stale_folder_in_use_is_kept(tmp_path, cache):
    a = fmu(tmp_path / "a.fmu", "a")
    old = extraction.extracted_folder(a)
    age(cache / old, extraction._STALE_S / 2)  # rebuilt, but a process used it recently
    fmu(a, "A")
    os.utime(a, ns=(os.stat(a).st_mtime_ns + 10**9,) * 2)
    new_process()
    new = extraction.extracted_folder(a)
    assert extraction.verify(old) and extraction.verify(new) and old != new


def test_using_a_folder_touches_its_marker(tmp_path, cache):
    a = fmu(tmp_path / "a.fmu", "a")
    folder = extraction.extracted_folder(a)
    age(cache / folder, 2 * extraction._STALE_S)
    new_process()
    assert extraction.extracted_folder(a) == folder  # unchanged FMU: the same folder
    assert time.time() - (cache / folder / extraction.MARKER).stat().st_mtime < 600
