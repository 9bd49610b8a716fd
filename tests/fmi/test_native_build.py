"""The native twins' packaging (issues 19 point 5 and 21 point 3): byte-reproducible
FMUs with a content GUID and a generated documentation page, and linux64 binaries that
need glibc 2.17 at most, whose libm results are those of the build machine's."""
from __future__ import annotations

import ctypes
import re
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import report
from taylor_npc.fmi import native
from taylor_npc.fmi.documentation import documentation_html
from taylor_npc.fmi.reproducible import (ZIP_DATE, content_guid, fmu_entries,
                                         normalise_model_description, with_documentation)

REBUILT = ("ArmController",)  # the largest; every model goes through the same build


def _guid(fmu: Path) -> str:
    text = fmu_entries(fmu)["modelDescription.xml"].decode("utf-8")
    return re.search(r'\sguid="([^"]*)"', text).group(1)


# ----------------------------------------------------------------- reproducible
def test_a_second_native_build_is_byte_identical(native_fmus, tmp_path):
    """Built again into another folder (other temporary paths, another time) than the
    session's build: the same zip bytes, members, order, dates and modes, the win64 DLLs
    included."""
    again = {p.stem: p for p in native.build_native(REBUILT, tmp_path)}
    for name in REBUILT:
        first, second = fmu_entries(native_fmus[name]), fmu_entries(again[name])
        assert list(first) == list(second), name
        differ = [n for n in first if first[n] != second[n]]
        assert differ == [], f"{name}: members that differ between two builds: {differ}"
        assert native_fmus[name].read_bytes() == again[name].read_bytes(), name
    platforms = {n.split("/")[1] for n in fmu_entries(again["ArmController"])
                 if n.startswith("binaries/")}
    report("native FMUs byte-identical across two builds", f"{list(REBUILT)}, {sorted(platforms)}")


@pytest.mark.parametrize("name", native.NATIVE_MODELS)
def test_native_zip_members_sorted_dated_with_modes(native_fmus, name):
    with zipfile.ZipFile(native_fmus[name]) as z:
        infos = z.infolist()
    names = [i.filename for i in infos]
    assert names[0] == "modelDescription.xml" and names[1:] == sorted(names[1:])
    assert {i.date_time for i in infos} == {ZIP_DATE}
    for info in infos:
        mode = info.external_attr >> 16
        assert mode == (0o100755 if info.filename.startswith("binaries/") else 0o100644), \
            info.filename
    text = fmu_entries(native_fmus[name])["modelDescription.xml"].decode("utf-8")
    assert "generationDateAndTime" not in text


def test_the_guid_is_the_content_guid_of_the_fmu_built_with_an_empty_guid(native_fmus,
                                                                          tmp_path):
    """Recomputed from the FMU's own files: its sources with an empty GUID in config.h,
    compiled for each platform it carries, and its other members."""
    name = "UnicycleReference"
    fmu = native_fmus[name]
    entries = fmu_entries(fmu)
    guid = _guid(fmu)
    config = entries["sources/config.h"].decode("utf-8")
    assert f'#define MODEL_GUID "{guid}"' in config
    blank = normalise_model_description(entries["modelDescription.xml"]).decode("utf-8")
    assert config == native.config_header(name, blank.replace('guid=""', f'guid="{guid}"'))
    sources = tmp_path / "sources"
    sources.mkdir()
    for arcname, data in entries.items():
        if arcname.startswith("sources/"):
            (sources / arcname.split("/", 1)[1]).write_bytes(data)
    (sources / "config.h").write_text(native.config_header(name, blank), encoding="utf-8")
    empty = {n: d for n, d in entries.items() if not n.startswith("binaries/")}
    empty["sources/config.h"] = (sources / "config.h").read_bytes()
    empty["modelDescription.xml"] = blank.encode("utf-8")
    platforms = sorted({n.split("/")[1] for n in entries if n.startswith("binaries/")})
    for platform in platforms:
        binary = native.compile_binary(name, platform, sources, tmp_path / platform)
        assert guid.encode("ascii") in entries[f"binaries/{platform}/{binary.name}"]
        assert guid.encode("ascii") not in binary.read_bytes()
        empty[f"binaries/{platform}/{binary.name}"] = binary.read_bytes()
    assert content_guid(empty) == guid
    report(f"{name}: GUID recomputed from its members ({', '.join(platforms)})", guid)


# --------------------------------------------------------------- documentation
@pytest.mark.parametrize("name", native.NATIVE_MODELS)
def test_every_native_fmu_carries_its_generated_documentation(native_fmus, name):
    entries = fmu_entries(native_fmus[name])
    page = entries["documentation/index.html"]
    assert page == with_documentation(entries, native.model_summary(name))[
        "documentation/index.html"]
    assert page == documentation_html(normalise_model_description(entries["modelDescription.xml"]),
                                      native.model_summary(name))
    text = page.decode("utf-8")
    from fmpy import read_model_description

    for v in read_model_description(str(native_fmus[name])).modelVariables:
        assert f"<td>{v.name}</td>" in text, v.name
    assert "fmi2DoStep" in text and "from fmpy" in text and "Native C twin" in text
    first = (native.NATIVE / "models" / f"{name}.c").read_text().splitlines()[0][3:]
    assert first.split(":")[0] in text  # the model file's header says what it computes
    if name == "ArmController":
        assert "(11)" in text and "(23)" in text and "(33)" in text


# ------------------------------------------------------------------ glibc floor
def _glibc_versions(binary: Path) -> dict:
    """symbol -> the GLIBC_x.y version it needs (``objdump -T``, undefined symbols)."""
    objdump = shutil.which("objdump")
    if objdump is None:
        pytest.fail("objdump not found: install binutils (gcc needs it too)")
    out = subprocess.run([objdump, "-T", str(binary)], capture_output=True, text=True,
                         check=True).stdout
    needs = {}
    for line in out.splitlines():
        m = re.search(r"\*UND\*\s+\S+\s+(?:\(?)(\w+?)_([\d.]+)\)?\s+(\S+)$", line)
        if m:
            needs[m.group(3)] = (m.group(1), tuple(int(x) for x in m.group(2).split(".")))
    return needs


def test_linux64_binaries_need_no_symbol_version_above_glibc_2_17(native_fmus, tmp_path):
    worst = {}
    for name, fmu in native_fmus.items():
        with zipfile.ZipFile(fmu) as z:
            binary = Path(z.extract(f"binaries/linux64/{name}.so", tmp_path / name))
        needs = _glibc_versions(binary)
        assert needs, f"{name}: objdump -T shows no versioned symbol"
        assert {ns for ns, _ in needs.values()} == {"GLIBC"}, (name, needs)
        too_new = {sym: ".".join(map(str, v)) for sym, (_, v) in needs.items()
                   if v > native.GLIBC_FLOOR}
        assert too_new == {}, (f"{name}.so needs {too_new}: bind them to an older version "
                               f"in native/platform/glibc_2_17.h")
        worst[name] = max(v for _, v in needs.values())
    report("highest GLIBC version a native linux64 binary needs",
           ".".join(map(str, max(worst.values()))))


def test_the_old_libm_versions_give_the_new_versions_bits(tmp_path, rng):
    """exp, log2 and pow bound to GLIBC_2.2.5 (the header) and to the build machine's
    default versions return the same bits, over the arguments the native numerics use
    (pow(x, 2..7) in the gains and the mass matrix, pow(err, -0.2) in the step-size
    control, exp of the references, log2 of the matrix exponential's norm)."""
    src = tmp_path / "libm_calls.c"
    src.write_text("#include <math.h>\n"
                   "double npc_exp(double x) { return exp(x); }\n"
                   "double npc_log2(double x) { return log2(x); }\n"
                   "double npc_pow(double x, double y) { return pow(x, y); }\n")
    libs = {}
    for label, extra in (("old", ["-include", str(native.GLIBC_HEADER)]), ("new", [])):
        out = tmp_path / f"libm_{label}.so"
        subprocess.run(["gcc", *native.CFLAGS, "-fPIC", "-shared", *extra, str(src), "-o",
                        str(out), "-lm"], check=True)
        libs[label] = ctypes.CDLL(str(out))
        for f in ("npc_exp", "npc_log2"):
            getattr(libs[label], f).argtypes = [ctypes.c_double]
            getattr(libs[label], f).restype = ctypes.c_double
        libs[label].npc_pow.argtypes = [ctypes.c_double, ctypes.c_double]
        libs[label].npc_pow.restype = ctypes.c_double
        if label == "old":
            assert all(v <= native.GLIBC_FLOOR for _, v in _glibc_versions(out).values())
    bits = lambda v: struct.pack("<d", v)  # noqa: E731
    n = 20000
    x = np.concatenate([10 ** rng.uniform(-8, 3, n), -10 ** rng.uniform(-8, 3, n)])
    cases = [("exp", (v,)) for v in rng.uniform(-700, 700, n)]
    cases += [("exp", (v,)) for v in -10 ** rng.uniform(-6, 2, n)]
    cases += [("log2", (v,)) for v in 10 ** rng.uniform(-10, 10, n)]
    cases += [("pow", (v, float(k))) for v in x for k in (2, 3, 4, 5, 6, 7)][:6 * n]
    cases += [("pow", (v, -0.2)) for v in 10 ** rng.uniform(-12, 2, n)]
    differ = [(f, a) for f, a in cases
              if bits(getattr(libs["old"], f"npc_{f}")(*a)) != bits(getattr(libs["new"], f"npc_{f}")(*a))]
    report("exp/log2/pow calls compared, old versions against the default ones", len(cases))
    assert differ == [], differ[:5]
