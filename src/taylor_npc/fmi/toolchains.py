"""C compilers for the native FMUs' binaries: gcc for linux64, mingw-w64 for win64.

The win64 binary is cross-compiled with the Debian package ``gcc-mingw-w64-x86-64``
(``x86_64-w64-mingw32-gcc``), which ``make toolchains`` installs (``make test`` runs it).
It is linked with ``-static-libgcc`` so that the DLL needs nothing a Windows machine
does not have (``KERNEL32.dll`` and the C runtime ``msvcrt.dll``); :func:`dll_imports`
and :func:`dll_exports` read its import and export tables with mingw-w64's objdump, so a
test can show both without Windows. :func:`wine` finds a wine to run win64 programs
where one is installed (nothing in the build or CI needs it).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Iterable, List, Optional, Sequence

__all__ = ["WIN64_CC", "WIN64_PACKAGE", "WIN64_SYSTEM_DLLS", "FMI2_CS_FUNCTIONS",
           "ToolchainError", "compiler", "compile_shared", "dll_exports", "dll_imports",
           "wine", "wine_path"]

WIN64_CC = "x86_64-w64-mingw32-gcc"
WIN64_OBJDUMP = "x86_64-w64-mingw32-objdump"
WIN64_PACKAGE = "gcc-mingw-w64-x86-64"

#: DLLs every 64-bit Windows provides; a win64 FMU binary may import these only.
WIN64_SYSTEM_DLLS = frozenset({"kernel32.dll", "msvcrt.dll", "user32.dll", "advapi32.dll"})

#: The entry points an FMI 2.0 co-simulation binary must export (FMI 2.0.4, 2.1 and 4.1;
#: model-exchange-only functions excluded).
FMI2_CS_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
    "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger",
    "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
    "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus")

#: Flags of every native binary: the sources are C99 and must build warning-free.
C_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror")


class ToolchainError(RuntimeError):
    """A compiler that is missing or failed; the message says which and what to do."""


def compiler(platform: str) -> Optional[str]:
    """The C compiler for ``platform`` (``"linux64"`` or ``"win64"``), or None if absent."""
    if platform == "linux64":
        return shutil.which(os.environ.get("CC", "gcc"))
    if platform == "win64":
        return shutil.which(WIN64_CC)
    raise ValueError(f"platform {platform!r}: expected linux64 or win64")


def compile_shared(platform: str, sources: Sequence[Path], include_dirs: Iterable[Path],
                   out: Path, defines: Iterable[str] = ()) -> Path:
    """Compile ``sources`` into the FMU binary ``out`` for ``platform``.

    Parameters
    ----------
    platform : {"linux64", "win64"}
        ``binaries/<platform>`` the result belongs in.
    sources : sequence of pathlib.Path
        C files.
    include_dirs : iterable of pathlib.Path
        ``-I`` directories.
    out : pathlib.Path
        ``<id>.so`` or ``<id>.dll``.
    defines : iterable of str
        ``-D`` macros (``NAME`` or ``NAME=VALUE``).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ToolchainError
        If the compiler is missing (the message names the package to install) or fails
        (the message carries its diagnostics).
    """
    cc = compiler(platform)
    if cc is None:
        hint = (f"install the Debian package {WIN64_PACKAGE} (`make toolchains` does, "
                f"as root)" if platform == "win64" else "install gcc")
        raise ToolchainError(f"no C compiler for {platform}: {hint}")
    if platform == "linux64":
        link = ["-fPIC", "-shared", "-fvisibility=hidden", "-Wl,--no-undefined", "-lm"]
    else:  # a DLL that needs no libgcc_s_seh-1.dll beside it
        link = ["-shared", "-static-libgcc", "-Wl,--no-undefined"]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *C_FLAGS, *(f"-I{d}" for d in include_dirs), *(f"-D{d}" for d in defines),
           *map(str, sources), "-o", str(out), *link]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ToolchainError(f"{Path(cc).name} failed for {out.name} ({platform}):\n"
                             f"{proc.stderr.strip()}")
    return out


def _objdump(dll: Path) -> str:
    tool = shutil.which(WIN64_OBJDUMP) or shutil.which("objdump")
    if tool is None:
        raise ToolchainError(f"no objdump for PE files: install {WIN64_PACKAGE}")
    proc = subprocess.run([tool, "-p", str(dll)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise ToolchainError(f"objdump -p {dll}: {proc.stderr.strip()}")
    return proc.stdout


def dll_exports(dll: Path) -> List[str]:
    """Names in the export table of a PE DLL (objdump's ``[Ordinal/Name Pointer] Table``)."""
    text = _objdump(dll)
    names = []
    in_table = False
    for line in text.splitlines():
        if "[Ordinal/Name Pointer] Table" in line:
            in_table = True
            continue
        if in_table:
            match = re.match(r"\s*\[\s*\d+\]\s+(?:\+base\[\s*\d+\]\s+[0-9a-fA-F]+\s+)?(\S+)",
                             line)
            if not match:
                if names:
                    break
                continue
            names.append(match.group(1))
    return names


def dll_imports(dll: Path) -> List[str]:
    """DLLs a PE DLL imports (objdump's ``DLL Name:`` lines), as written there."""
    return re.findall(r"DLL Name:\s*(\S+)", _objdump(dll))


def wine() -> Optional[str]:
    """A wine loader for 64-bit programs, or None (Debian's wine64 package puts it in
    ``/usr/lib/wine``, the ``wine`` package adds ``/usr/bin/wine``)."""
    for name in ("wine64", "wine"):
        found = shutil.which(name)
        if found:
            return found
    fallback = Path("/usr/lib/wine/wine64")
    return str(fallback) if fallback.is_file() else None


def wine_path(path: Path) -> str:
    """The Windows path wine gives a POSIX path (its drive ``Z:`` is ``/``)."""
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")
