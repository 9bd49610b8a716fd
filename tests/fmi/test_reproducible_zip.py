"""The FMU zip writer (``taylor_npc.fmi.reproducible.write_fmu``) keeps the deflate
stream of large members by content and replays it for the next FMU bundling the same
bytes: the files it writes are byte for byte what zipfile writes compressing afresh."""
import random
import zipfile

from taylor_npc.fmi import reproducible as r


def entries():
    rng = random.Random(7)
    big = bytes(rng.getrandbits(8) for _ in range(150_000)) + b"libpython" * 20_000
    return {"modelDescription.xml": b'<fmiModelDescription fmiVersion="2.0" guid="{x}"/>',
            "binaries/linux64/Model.so": big, "resources/small.py": b"x = 1\n",
            "resources/python/lib/big.pyc": big[: r._KEEP_FROM + 1]}


def zipfile_writes(path, members):
    """What write_fmu wrote before it kept streams: zipfile.writestr, member by member."""
    members = dict(members)
    members["modelDescription.xml"] = r.normalise_model_description(
        members["modelDescription.xml"], r.content_guid(members))
    with zipfile.ZipFile(path, "w") as out:
        for name in sorted(members, key=r._order):
            info = zipfile.ZipInfo(name, r.ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = (0o100755 if name.startswith("binaries/") else 0o100644) << 16
            out.writestr(info, members[name], compresslevel=r._COMPRESS_LEVEL)
    return path.read_bytes()


def test_replayed_streams_give_the_bytes_zipfile_gives(tmp_path, monkeypatch):
    monkeypatch.setattr(r, "_DEFLATED", {})
    expected = zipfile_writes(tmp_path / "zipfile.fmu", entries())
    cold = r.write_fmu(tmp_path / "cold.fmu", entries()).read_bytes()
    assert len(r._DEFLATED) == 2  # the two members of 64 KiB or more
    warm = r.write_fmu(tmp_path / "warm.fmu", entries()).read_bytes()
    assert cold == expected and warm == expected
    with zipfile.ZipFile(tmp_path / "warm.fmu") as z:
        assert z.testzip() is None
        assert z.read("binaries/linux64/Model.so") == entries()["binaries/linux64/Model.so"]


def test_a_member_with_other_bytes_is_compressed_afresh(tmp_path, monkeypatch):
    monkeypatch.setattr(r, "_DEFLATED", {})
    r.write_fmu(tmp_path / "a.fmu", entries())
    changed = entries()
    changed["binaries/linux64/Model.so"] = changed["binaries/linux64/Model.so"][::-1]
    expected = zipfile_writes(tmp_path / "zipfile.fmu", changed)
    assert r.write_fmu(tmp_path / "b.fmu", changed).read_bytes() == expected
    assert len(r._DEFLATED) == 3


def test_the_export_library_is_compiled_again_when_a_source_changes(tmp_path):
    """Each Python FMU of a build takes the export library compiled once per process
    (``runtime._EXPORT_BUILT``), keyed by every file of its source folders: another
    byte in one of them is another key."""
    import shutil

    from taylor_npc.fmi import runtime

    glue, bridge = tmp_path / "glue", tmp_path / "bridge"
    shutil.copytree(runtime.GLUE_DIR, glue)
    shutil.copytree(runtime.EXPORT_DIR, bridge)
    python = runtime.BuildPython.current()
    key = runtime._export_key(python, glue, bridge)
    assert runtime._export_key(python, glue, bridge) == key
    (glue / "fmi2.c").write_text((glue / "fmi2.c").read_text() + "\n/* changed */\n")
    changed = runtime._export_key(python, glue, bridge)
    (bridge / "boot.py").write_text((bridge / "boot.py").read_text() + "\n# changed\n")
    assert len({key, changed, runtime._export_key(python, glue, bridge)}) == 3
