"""The FMU build keeps what is unchanged, shares a cache between processes, reports
progress, and turns a full folder into one line (issue 23 points 3, 4 and 6; issues 24
and 25).

Everything runs the real ``build_fmu.py`` (or ``taylor-npc build-fmus``) on the real
adapters; the cache folder is the test sessions' own (``conftest.FMU_CACHE``) where a
test needs FMUs it does not build, and a fresh one where it must build.
"""
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import report

pytest.importorskip("pythonfmu")

ROOT = Path(__file__).resolve().parents[2]
BUILD = [sys.executable, str(ROOT / "build_fmu.py")]
NAMES = ["ArmController", "UnicycleController", "ArmReference", "UnicycleReference",
         "TwoLinkArm", "Unicycle", "ComputedTorqueController", "KanayamaController",
         "NmpcController"]

needs_root = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("unshare") is None,
    reason="mounting a tmpfs needs root and unshare (a private mount namespace; CI is root)")


def build(*args, **kw) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "TAYLOR_NPC_FMU_CACHE"}
    return subprocess.run([*BUILD, *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=900, **kw)


def fmu_lines(stderr: str) -> dict:
    """``{"X.fmu": how}`` from the progress lines of a build."""
    out = {}
    for line in stderr.splitlines():
        m = re.fullmatch(r"(\w+\.fmu): (up to date|from the cache)", line)
        n = re.fullmatch(r"\[\s*\d+/\d+\] (\w+\.fmu) built  \d+:\d\d elapsed, ETA \d+:\d\d", line)
        if m:
            out[m.group(1)] = m.group(2)
        elif n:
            out[n.group(1)] = "built"
    return out


# ------------------------------------------------------------------ up to date, cache
def test_a_second_build_is_up_to_date_and_rewrites_nothing(fmus, fmu_cache, tmp_path):
    """build_fmu.py twice into one folder: the first copies every FMU from the cache the
    session filled (the key is the same in another process), the second says "up to
    date" for each and writes no file; --quiet then prints nothing but the paths."""
    out = tmp_path / "fmus"
    first = build("--out", out, "--cache", fmu_cache)
    assert first.returncode == 0, first.stderr
    assert first.stdout.split() == [str(out / f"{n}.fmu") for n in NAMES]
    assert fmu_lines(first.stderr) == {f"{n}.fmu": "from the cache" for n in NAMES}
    assert all((out / f"{n}.fmu").read_bytes() == fmus[n].read_bytes() for n in NAMES)
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}

    second = build("--out", out, "--cache", fmu_cache)
    assert second.returncode == 0, second.stderr
    assert second.stderr.splitlines() == [f"{n}.fmu: up to date" for n in NAMES]
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == written

    quiet = build("--out", out, "--cache", fmu_cache, "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == ""
    assert quiet.stdout == first.stdout
    assert not list(out.glob("*.partial"))


def test_a_replaced_fmu_is_not_up_to_date(fmus, fmu_cache, tmp_path):
    out = tmp_path / "fmus"
    assert build("ArmReference", "--out", out, "--cache", fmu_cache).returncode == 0
    shutil.copy(fmus["TwoLinkArm"], out / "ArmReference.fmu")  # another file, same name
    again = build("ArmReference", "--out", out, "--cache", fmu_cache)
    assert fmu_lines(again.stderr) == {"ArmReference.fmu": "from the cache"}
    assert (out / "ArmReference.fmu").read_bytes() == fmus["ArmReference"].read_bytes()


def test_two_processes_build_one_fmu_once(tmp_path):
    """Two builds of the same FMU at once with one (empty) cache: one builds it, the
    other waits on its lock and copies it, whichever starts first; the build's line has
    the elapsed time and an ETA."""
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([*BUILD, "ArmReference", "--light", "--out",
                               str(tmp_path / f"out{i}"), "--cache", str(cache)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in (0, 1)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    hows = sorted(fmu_lines(err)["ArmReference.fmu"] for _, err in outs)
    report("the two processes", hows)
    assert hows == ["built", "from the cache"]
    assert (tmp_path / "out0" / "ArmReference.fmu").read_bytes() == \
        (tmp_path / "out1" / "ArmReference.fmu").read_bytes()
    assert len(list(cache.rglob("*.fmu"))) == 1


def test_native_out_is_the_folder_given(fmu_cache, tmp_path, capsys):
    """``build-fmus --native --out DIR`` writes DIR/<name>.fmu, not DIR/native/."""
    from taylor_npc import cli

    out = tmp_path / "mine"
    assert cli.main(["build-fmus", "--native", "ArmReference", "TwoLinkArm", "--out", str(out),
                     "--cache", str(fmu_cache), "--quiet"]) == 0
    assert capsys.readouterr().out.split() == [str(out / "ArmReference.fmu"),
                                               str(out / "TwoLinkArm.fmu")]
    assert sorted(p.name for p in out.glob("*.fmu")) == ["ArmReference.fmu", "TwoLinkArm.fmu"]
    assert not (out / "native").exists()


def test_an_unknown_native_name_is_one_line_and_exit_2(tmp_path, capsys):
    from taylor_npc import cli

    assert cli.main(["build-fmus", "--native", "NmpcController", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NmpcController" in err[0] and "ArmController" in err[0]


# ---------------------------------------------------------------------------- keys
def test_the_key_follows_what_the_fmu_is_built_from_and_nothing_else(build_module, tmp_path,
                                                                    monkeypatch):
    """A copy of the core: a changed module the FMU bundles, a changed build module and
    a new file in the export library's folder change ArmReference's key; a changed
    module it does not bundle (the report) does not, nor does the copy's location."""
    b = build_module
    from taylor_npc.fmi import runtime

    core = tmp_path / "core" / "taylor_npc"
    shutil.copytree(b.CORE, core, ignore=shutil.ignore_patterns("__pycache__"))
    script, support = b.ADAPTERS["ArmReference"], b.support_files("ArmReference")

    def key():
        return b.fmu_key(script, support, core=core)

    k0 = key()
    assert k0 == b.fmu_key(script, support)  # the copy: same files, another folder
    assert b.fmu_key(script, support, light=True) != k0
    plots = core / "report" / "plots.py"
    plots.write_text(plots.read_text() + "\n# not in the FMU\n")
    assert key() == k0
    refs = core / "control" / "references.py"
    refs.write_text(refs.read_text() + "\n# bundled\n")
    k1 = key()
    assert k1 != k0
    reproducible = core / "fmi" / "reproducible.py"
    reproducible.write_text(reproducible.read_text() + "\n# the build's code\n")
    k2 = key()
    assert k2 not in (k0, k1)
    export = tmp_path / "export"
    shutil.copytree(runtime.EXPORT_DIR, export)
    monkeypatch.setattr(runtime, "EXPORT_DIR", export)
    assert key() == k2
    (export / "npc_extra.c").write_text("/* a file the glue may add */\n")
    k3 = key()
    assert k3 not in (k0, k1, k2)
    glue = tmp_path / "src"  # the FMI glue the export library is compiled from, too
    shutil.copytree(runtime.GLUE_DIR, glue)
    monkeypatch.setattr(runtime, "GLUE_DIR", glue)
    assert key() == k3
    (glue / "fmi2.c").write_text((glue / "fmi2.c").read_text() + "\n/* a changed rule */\n")
    assert key() not in (k0, k1, k2, k3)


def test_the_native_key_covers_every_file_of_the_native_folder(build_module, tmp_path,
                                                                monkeypatch):
    from taylor_npc.fmi import native

    folder = tmp_path / "native"
    shutil.copytree(native.NATIVE, folder)
    monkeypatch.setattr(native, "NATIVE", folder)
    k0 = build_module.native_key("ArmReference")
    assert build_module.native_key("TwoLinkArm") != k0
    assert build_module.native_key("ArmReference", platforms=("linux64",)) != \
        build_module.native_key("ArmReference", platforms=("linux64", "win64"))
    (folder / "src" / "npc_new_part.c").write_text("/* a new file of the glue */\n")
    assert build_module.native_key("ArmReference") != k0


def test_the_cache_keeps_the_most_recently_used_entries(build_module, tmp_path):
    from taylor_npc.fmi import build

    folder = tmp_path / "bundled" / "ArmReference"
    folder.mkdir(parents=True)
    entries = []
    for i in range(build.CACHE_KEEP + 2):
        entry = folder / f"{i:064x}.fmu"
        entry.write_bytes(b"x")
        os.utime(entry, ns=(10**18 + i, 10**18 + i))
        entries.append(entry)
    build._prune(folder, keep=entries[0])  # the oldest, but the one just used
    assert sorted(p.name for p in folder.glob("*.fmu")) == sorted(
        p.name for p in [entries[0], *entries[-build.CACHE_KEEP:]])


# ------------------------------------------------------------------ storage faults
def in_namespace(tmp_path: Path, script: str) -> subprocess.CompletedProcess:
    """A shell script as root in a private mount namespace (its mounts vanish with it)."""
    sh = tmp_path / "script.sh"
    sh.write_text("set -u\n" + textwrap.dedent(script))
    env = {k: v for k, v in os.environ.items() if k != "TAYLOR_NPC_FMU_CACHE"}
    env["PY"] = sys.executable
    return subprocess.run(["unshare", "-m", "--propagation", "private", "sh", str(sh)],
                          env=env, capture_output=True, text=True, timeout=600)


@needs_root
@pytest.mark.parametrize("size", ["1m", "24m"])
def test_a_full_temporary_folder_is_one_line_naming_it(tmp_path, size):
    """$TMPDIR on a tmpfs too small for a self-contained build, full early (the export
    library's compilation, 1 MB) or in the middle (the bundle: numpy, libpython; 24 MB):
    exit 1, one line naming the temporary folder (not a library file), and nothing left
    in it or in the output folder."""
    tmp, out = tmp_path / "tmp", tmp_path / "out"
    tmp.mkdir()
    res = in_namespace(tmp_path, f"""\
        mount -t tmpfs -o size={size} tmpfs {tmp}
        TMPDIR={tmp} "$PY" {ROOT / 'build_fmu.py'} ArmReference --out {out} \
            --cache {tmp_path / 'cache'} --quiet > {tmp_path}/out.txt 2> {tmp_path}/err
        echo $? > {tmp_path}/rc
        ls -A {tmp} > {tmp_path}/left
        """)
    assert res.returncode == 0, res.stderr
    err = (tmp_path / "err").read_text()
    report(f"build-fmus with a {size} TMPDIR", err.strip())
    assert (tmp_path / "rc").read_text().strip() == "1", err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"build_fmu.py: error: the temporary folder {tmp} is full")
    assert "TMPDIR" in lines[0] and "libpython" not in lines[0]
    assert (tmp_path / "left").read_text() == ""
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith((".partial", ".fmu"))]


@needs_root
def test_a_full_output_folder_leaves_no_partial_fmu(fmus, fmu_cache, tmp_path):
    """--out on a 4 MB tmpfs (an FMU is 20 MB): exit 1, one line naming the FMU it could
    not write, and no ``*.fmu.partial`` left (issue 24)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    res = in_namespace(tmp_path, f"""\
        mount -t tmpfs -o size=4m tmpfs {disk}
        "$PY" {ROOT / 'build_fmu.py'} ArmReference --out {disk} --cache {fmu_cache} \
            2> {tmp_path}/err
        echo $? > {tmp_path}/rc
        ls -A {disk} > {tmp_path}/left
        """)
    assert res.returncode == 0, res.stderr
    err = (tmp_path / "err").read_text()
    assert (tmp_path / "rc").read_text().strip() == "1", err
    assert err.strip().splitlines()[-1] == (f"build_fmu.py: error: cannot write "
                                           f"{disk}/ArmReference.fmu: No space left on device")
    assert not [line for line in err.splitlines() if "error" in line][:-1]
    assert (tmp_path / "left").read_text().split() == [".taylor-npc-build"]


@needs_root
def test_a_full_cache_leaves_no_partial_entry(tmp_path):
    """--cache on a tmpfs too small for the (light) FMU just built: exit 1, one line
    naming the cache, no partial entry; the output folder holds no FMU."""
    cache, out = tmp_path / "cache", tmp_path / "out"
    cache.mkdir()
    res = in_namespace(tmp_path, f"""\
        mount -t tmpfs -o size=64k tmpfs {cache}
        "$PY" {ROOT / 'build_fmu.py'} ArmReference --light --out {out} --cache {cache} \
            --quiet 2> {tmp_path}/err
        echo $? > {tmp_path}/rc
        find {cache} -type f > {tmp_path}/left
        """)
    assert res.returncode == 0, res.stderr
    err = (tmp_path / "err").read_text()
    assert (tmp_path / "rc").read_text().strip() == "1", err
    assert err.strip().splitlines() == [f"build_fmu.py: error: cannot write the FMU cache "
                                        f"{cache}/light/ArmReference: No space left on device"]
    assert [Path(p).suffix for p in (tmp_path / "left").read_text().split()] == [".lock"]
    assert not list(out.glob("*.fmu*"))
