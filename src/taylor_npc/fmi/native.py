"""Native twins: C source-code FMUs with the Python FMUs' interface, derived from it.

One declaration
    The variables of a native FMU are not listed anywhere in C. :func:`declaration`
    instantiates the Python twin's adapter class (``fmu_src/<Model>.py`` or
    ``plants/<Model>.py``) and takes the model description it writes
    (:meth:`NpcSlave.to_xml`); :func:`model_description` keeps every element of it
    (units, type definitions, variables with their value references, causality,
    variability, start, min, max, the model structure) and changes only what the native
    implementation changes (no execution tool, FMU state, source files, GUID);
    :func:`config_header` writes the C header of value references, start values and
    the variable table from that same description.

Build
    :func:`build_native` writes, per model, ``<Model>.fmu`` with ``sources/`` (the glue
    ``native/src``, the model ``native/models/<Model>.c``, the standard FMI headers and
    the generated ``config.h``: C99, no other dependency), a binary per platform
    (``linux64`` with gcc here; :data:`PLATFORMS` maps a platform to its compiler
    command, so another platform is one entry) and ``documentation/index.html``
    generated from the model description and the model file's header comment.

Reproducible
    Two builds write the same bytes (the rules of :mod:`taylor_npc.fmi.reproducible`:
    sorted members, fixed dates and modes, no generation date). The compiler runs in
    ``sources/`` on relative names, so no temporary path reaches a binary; the win64
    linker writes no time stamp and takes its default image base (not one hashed from
    the output path). The GUID is compiled into
    the binaries (``fmi2Instantiate`` checks it), so it cannot be a hash of them: it is
    the content GUID (:func:`taylor_npc.fmi.reproducible.content_guid`) of every member
    as built with an empty GUID, binaries included; the binaries are then built again
    with it. A changed source, declaration, flag or compiler changes it; nothing else.

glibc floor
    The linux64 binaries need no symbol version above GLIBC_2.17 (manylinux2014):
    ``native/platform/glibc_2_17.h``, force-included by the build, binds the libm
    functions that glibc 2.29 versioned anew to their base versions.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, tostring

from .reproducible import (MODEL_DESCRIPTION, content_guid, normalise_model_description,
                           with_documentation, write_fmu)

__all__ = ["NATIVE_MODELS", "PLATFORMS", "GLIBC_FLOOR", "NativeBuildError", "declaration",
           "model_description", "model_summary", "config_header", "stage_sources",
           "compile_binary", "default_platforms", "build_native"]

ROOT = Path(__file__).resolve().parents[3]
NATIVE = ROOT / "native"
ADAPTER_DIRS = (ROOT / "fmu_src", ROOT / "plants")

#: Every FMU that has a native twin (the Python adapter of the same name declares it).
NATIVE_MODELS = ("ArmController", "UnicycleController", "ArmReference", "UnicycleReference",
                 "TwoLinkArm", "Unicycle", "ComputedTorqueController", "KanayamaController")

#: C flags of the binaries built here: strict C99; no contraction of a*b+c into an FMA
#: and no folding of pow(x, 2) into x*x, both of which change a rounding the Python twin
#: does not make (CPython's ``x**2`` calls libm's pow; a 1-ulp difference in the step-size
#: controller's error moves every later step). The sources build with any C99 compiler
#: and flags; those two only keep the binaries equal to the Python twin to the bit.
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-ffp-contract=off",
          "-fno-builtin-pow")

#: The oldest glibc the linux64 binaries run with, and the header that makes it so.
GLIBC_FLOOR = (2, 17)
GLIBC_HEADER = NATIVE / "platform" / "glibc_2_17.h"

GENERATION_TOOL = "taylor-npc native (declaration from the pythonfmu adapter)"


class NativeBuildError(RuntimeError):
    """A native FMU cannot be built; the message names the model and the reason."""


# --------------------------------------------------------------------- declaration
def _adapter_script(name: str) -> Path:
    for folder in ADAPTER_DIRS:
        script = folder / f"{name}.py"
        if script.is_file():
            return script
    raise NativeBuildError(f"{name}: no Python adapter {name}.py in "
                           f"{', '.join(str(d) for d in ADAPTER_DIRS)}")


def declaration(name: str) -> Element:
    """The model description the Python twin of ``name`` declares (its ``to_xml()``).

    Parameters
    ----------
    name : str
        Model identifier, one of :data:`NATIVE_MODELS`.

    Returns
    -------
    xml.etree.ElementTree.Element
        ``<fmiModelDescription>`` as pythonfmu and :class:`NpcSlave` write it.
    """
    script = _adapter_script(name)
    for folder in (*map(str, ADAPTER_DIRS), str(ROOT / "src")):
        if folder not in sys.path:
            sys.path.insert(0, folder)
    spec = importlib.util.spec_from_file_location(f"_npc_declaration_{name}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cls = getattr(module, name, None)
    if cls is None:
        raise NativeBuildError(f"{name}: {script} defines no class {name}")
    instance = cls(instance_name=f"{name}-declaration")
    return instance.to_xml()


def _pretty(root: Element) -> str:
    return minidom.parseString(tostring(root, encoding="unicode")).toprettyxml(indent="  ")


def model_description(name: str, declared: Optional[Element] = None) -> str:
    """The native FMU's ``modelDescription.xml``: the declaration, natively implemented.

    Kept verbatim: units, type definitions, log categories, default experiment, every
    ``ScalarVariable`` and the model structure. Changed: the generation tool, the GUID
    (empty: :func:`build_native` writes the content GUID) and ``<CoSimulation>`` (no
    execution tool; FMU state get/set and serialisation; the ``<SourceFiles>``).
    """
    root = declared if declared is not None else declaration(name)
    root.set("generationTool", GENERATION_TOOL)
    root.attrib.pop("generationDateAndTime", None)
    cs = root.find("CoSimulation")
    if cs is None:
        raise NativeBuildError(f"{name}: the declaration has no <CoSimulation>")
    keep = {"modelIdentifier": name}
    cs.attrib.clear()
    cs.attrib.update(keep)
    cs.set("needsExecutionTool", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canInterpolateInputs", "false")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    cs.set("canNotUseMemoryManagementFunctions", "true")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("providesDirectionalDerivative", "false")
    for child in list(cs):
        cs.remove(child)
    files = SubElement(cs, "SourceFiles")
    for source in _c_sources(name):
        SubElement(files, "File", name=source.name)
    root.set("guid", "")
    return _pretty(root)


# -------------------------------------------------------------------- C header
def config_header(name: str, description_xml: str) -> str:
    """``config.h`` of a native model, from its ``modelDescription.xml`` alone.

    Value references as an enum ``vr_<name>``, the variable table the glue checks
    against (:func:`taylor_npc.fmi.declaration.c_table`: type, causality, variability,
    start, min and max, a ``declaredType``'s min/max when the variable has none, the
    exclusive minimum and integer-ness of the tool annotation), the step limit and
    ``DIRECT_FEEDTHROUGH`` from the outputs' dependencies.
    """
    from xml.etree.ElementTree import fromstring

    from .declaration import DeclarationError, c_table, read_declaration

    try:
        decl = read_declaration(description_xml)
    except DeclarationError as exc:
        raise NativeBuildError(f"{name}: {exc}") from None
    for v in decl.variables:
        if not v.name.isidentifier():
            raise NativeBuildError(f"{name}: variable {v.name!r} is not a C identifier")
        if v.type == "String":
            raise NativeBuildError(f"{name}: variable {v.name} is of type String, which "
                                   f"the native models do not support")
    enum = [f"    vr_{v.name} = {v.vr}" for v in decl.variables]
    guid = fromstring(description_xml).get("guid")
    period = -1 if decl.sample_period is None else decl.sample_period
    return f"""/* Generated by taylor_npc.fmi.native from the declaration of the Python twin
 * ({name}.py through modelDescription.xml). Do not edit: rebuild. */
#ifndef CONFIG_H
#define CONFIG_H

#define MODEL_NAME "{name}"
#define MODEL_GUID "{guid}"
#define N_VARIABLES {len(decl.variables)}
#define DIRECT_FEEDTHROUGH {int(decl.direct_feedthrough)}
#define NPC_SAMPLE_PERIOD {period}L /* value reference of the sample period, -1: none */
#define NPC_MAX_SAMPLES_PER_STEP {decl.max_samples_per_step!r}

enum {{
{(","+chr(10)).join(enum)}
}};

#define NPC_VARIABLE_TABLE {{ \\
{c_table(decl)} \\
}}

#include "{name}.h"

#endif /* CONFIG_H */
"""


# ------------------------------------------------------------------- sources
def _c_sources(name: str) -> List[Path]:
    model = NATIVE / "models" / f"{name}.c"
    if not model.is_file():
        raise NativeBuildError(f"{name}: no native model {model}")
    return [NATIVE / "src" / "fmi2.c", NATIVE / "src" / "npc_slave.c",
            NATIVE / "src" / "npc_core.c", model]


def _headers(name: str) -> List[Path]:
    """The standard FMI headers, the glue's and the model's own (those it includes)."""
    models = NATIVE / "models"
    text = (models / f"{name}.c").read_text(encoding="utf-8")
    own = [models / f"{name}.h"] + [
        models / line.split('"')[1] for line in text.splitlines()
        if line.startswith('#include "') and (models / line.split('"')[1]).is_file()]
    return [*sorted((NATIVE / "include").glob("*.h")), *sorted((NATIVE / "src").glob("*.h")),
            *dict.fromkeys(own)]


def stage_sources(name: str, sources_dir: Path, description_xml: str) -> List[Path]:
    """Write the FMU's ``sources/``: everything a C99 compiler needs, nothing else.

    Returns the ``.c`` files (the ``<SourceFiles>`` of the model description).
    """
    sources_dir.mkdir(parents=True, exist_ok=True)
    for path in (*_c_sources(name), *_headers(name)):
        shutil.copy2(path, sources_dir / path.name)
    (sources_dir / "config.h").write_text(config_header(name, description_xml),
                                          encoding="utf-8")
    return [sources_dir / p.name for p in _c_sources(name)]


def model_summary(name: str) -> str:
    """What the native model computes: the header comment of ``native/models/<name>.c``
    (its equations, with the paper's numbers), for ``documentation/index.html``."""
    text = (NATIVE / "models" / f"{name}.c").read_text(encoding="utf-8")
    if not text.startswith("/*") or "*/" not in text:
        raise NativeBuildError(f"{name}: native/models/{name}.c does not start with a "
                               f"comment saying what it computes")
    lines = text[2:text.index("*/")].splitlines()
    body = [line.strip()[2:] if line.strip().startswith("* ") else line.strip().lstrip("*")
            for line in lines]
    return "\n".join(body).strip() + (
        "\n\nNative C twin of the Python FMU of the same name: the same variables and "
        "behaviour, C99 sources in sources/.")


# ------------------------------------------------------------------ binaries
def _gcc_linux64(sources: Sequence[str], include: str, out: Path) -> List[str]:
    return ["gcc", *CFLAGS, "-fPIC", "-shared", "-fvisibility=hidden",
            "-include", str(GLIBC_HEADER), f"-I{include}", *sources, "-o", str(out), "-lm"]


def _mingw_win64(sources: Sequence[str], include: str, out: Path) -> List[str]:
    # FMI2_Export is __declspec(dllexport) on _WIN32 (fmi2Functions.h); -static-libgcc:
    # the DLL imports only KERNEL32.dll and msvcrt.dll, which every Windows has.
    # Reproducible: no time stamp in the PE header, and the default image base instead
    # of one hashed from the output path (the DLL is DYNAMIC_BASE: Windows relocates it
    # anyway).
    from .toolchains import WIN64_CC

    return [WIN64_CC, *CFLAGS, "-shared", "-static-libgcc", "-Wl,--no-undefined",
            "-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base",
            f"-I{include}", *sources, "-o", str(out)]


#: platform -> (binary suffix, compile command builder(source names, include dir,
#: output)); the command runs in the sources folder.
PLATFORMS: Dict[str, tuple] = {
    "linux64": (".so", _gcc_linux64),
    "win64": (".dll", _mingw_win64),  # mingw-w64 cross-compiler: `make toolchains`
}


def default_platforms() -> tuple:
    """linux64, and win64 where the mingw-w64 cross-compiler is installed."""
    from .toolchains import WIN64_CC

    return ("linux64", "win64") if shutil.which(WIN64_CC) else ("linux64",)


def compile_binary(name: str, platform: str, sources_dir: Path, out_dir: Path) -> Path:
    """Compile ``binaries/<platform>/<name><suffix>`` from ``sources_dir`` alone."""
    if platform not in PLATFORMS:
        raise NativeBuildError(f"{name}: unknown platform {platform!r}; known: "
                               f"{', '.join(PLATFORMS)}")
    suffix, command = PLATFORMS[platform]
    out_dir.mkdir(parents=True, exist_ok=True)
    out = Path(out_dir).resolve() / f"{name}{suffix}"
    # relative names, run in sources/: the binary records no path of this build
    cmd = command([p.name for p in _c_sources(name)], ".", out)
    if shutil.which(cmd[0]) is None:
        hint = ("; install the Debian package gcc-mingw-w64-x86-64 (`make toolchains` does, "
                "as root)" if platform == "win64" else "")
        raise NativeBuildError(f"{name}: compiler {cmd[0]} for {platform} not found{hint}")
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=sources_dir)
    if run.returncode != 0:
        raise NativeBuildError(f"{name}: {platform} compilation failed:\n{run.stderr}")
    return out


def _members(name: str, xml: str, platforms: Sequence[str], summary: str,
             folder: Path) -> Dict[str, bytes]:
    """Every member of the FMU for the model description ``xml`` (whose GUID config.h
    gets), staged and compiled in ``folder``: arcname -> bytes."""
    if folder.exists():
        shutil.rmtree(folder)
    stage_sources(name, folder / "sources", xml)
    for platform in platforms:
        compile_binary(name, platform, folder / "sources", folder / "binaries" / platform)
    entries = {path.relative_to(folder).as_posix(): path.read_bytes()
               for path in sorted(folder.rglob("*")) if path.is_file()}
    entries[MODEL_DESCRIPTION] = xml.encode("utf-8")
    return with_documentation(entries, summary)


def build_native(names: Optional[Iterable[str]] = None, dest: Path = ROOT / "build" / "fmus" / "native",
                 platforms: Optional[Sequence[str]] = None) -> List[Path]:
    """Build native source-code FMUs with a binary per platform, reproducibly.

    Parameters
    ----------
    names : iterable of str, optional
        Model identifiers (default: all of :data:`NATIVE_MODELS`).
    dest : pathlib.Path
        Where ``<Model>.fmu`` is written (default ``build/fmus/native``).
    platforms : sequence of str, optional
        Keys of :data:`PLATFORMS` (default :func:`default_platforms`).

    Returns
    -------
    list of pathlib.Path
        The FMUs, in the order of ``names``.

    Notes
    -----
    The GUID is the content GUID of the members built with an empty GUID (the module
    docstring, "Reproducible"), so every binary is compiled twice.
    """
    names = list(NATIVE_MODELS if not names else names)
    platforms = default_platforms() if platforms is None else tuple(platforms)
    unknown = sorted(set(names) - set(NATIVE_MODELS))
    if unknown:
        raise NativeBuildError(f"no native twin of {', '.join(unknown)}; known: "
                               f"{', '.join(NATIVE_MODELS)}")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    # the declarations import the Python adapters: here, in this thread; the compilers
    # then run one model per core
    declared = [(name, model_description(name), model_summary(name)) for name in names]
    with ThreadPoolExecutor(max_workers=max(1, min(len(names), os.cpu_count() or 1))) as pool:
        futures = [pool.submit(_build_one, name, xml, summary, platforms, dest)
                   for name, xml, summary in declared]
        return [future.result() for future in futures]


def _build_one(name: str, xml: str, summary: str, platforms: Sequence[str],
               dest: Path) -> Path:
    with tempfile.TemporaryDirectory(prefix=f"npc_native_{name}_") as tmp:
        folder = Path(tmp) / "fmu"
        guid = content_guid(_members(name, xml, platforms, summary, folder))  # empty GUID
        final = normalise_model_description(xml.encode("utf-8"), guid).decode("utf-8")
        entries = _members(name, final, platforms, summary, folder)
    return write_fmu(dest / f"{name}.fmu", entries, guid=guid)
