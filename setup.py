"""Packaging beyond pyproject.toml: the FMU adapters ship inside the wheel.

``fmu_src/`` and ``plants/`` stay the one copy of the adapters in the repository; the
wheel carries them (and ``native/``, whose FMI glue the export library compiles) as
package data ``taylor_npc/fmi/adapters/{fmu_src,plants,native}/`` so that
``taylor-npc build-fmus`` works from an installed package (see
``taylor_npc.fmi.build.adapter_root``).

The master's compiled stepping loop, ``src/taylor_npc/cosim/kernel.c``, is built as the
extension ``taylor_npc.cosim._kernel``: a plain C library (no Python API) that
``taylor_npc.cosim.kernel`` loads with ctypes. It is optional: without a C compiler the
package installs and the master runs its Python loop, saying so once
(docs/performance.md, "Master engines"). The same holds for
``src/taylor_npc/archive/messages.c``, ``taylor_npc.archive._messages``: a run file's
records assembled in C, else in Python. Everything else is in pyproject.toml.
"""
from pathlib import Path

from setuptools import Extension, find_packages, setup

#: package name -> folder, for fmu_src/, plants/, native/ (the FMI glue the export library
#: compiles, native/src/fmi2.c, and its headers) and each folder below them (fmu_src/export
#: holds boot.py: a folder of data files that setuptools must be told is a package)
ADAPTERS = {
    "taylor_npc.fmi.adapters." + ".".join(d.parts): d.as_posix()
    for top in ("fmu_src", "plants", "native")
    for d in [Path(top), *sorted(p for p in Path(top).rglob("*") if p.is_dir())]
    if "__pycache__" not in d.parts
}

KERNEL = Extension(
    "taylor_npc.cosim._kernel",
    sources=["src/taylor_npc/cosim/kernel.c"],
    include_dirs=["native/include"],  # the standard FMI 2.0 headers, as the native twins'
    extra_compile_args=["-std=c99", "-O2", "-Wall", "-Wextra"],
    optional=True,
)

#: PyYAML's own libyaml, driven from C (taylor_npc.common.libyaml): the limits of a large
#: study or system file counted with no Python object per event (libyaml_count.c), and
#: the events handed to the YAML builder as plain tuples (libyaml_events.c). The
#: libyaml functions are taken at run time from PyYAML's extension, so building needs
#: only libyaml's header (yaml.h; `make headers`). Optional: without it the builder
#: reads PyYAML's CParser events and checks the limits alone, at Python's speed.
LIBYAML = Extension(
    "taylor_npc.common._libyaml",
    sources=["src/taylor_npc/common/libyaml_count.c", "src/taylor_npc/common/libyaml_events.c"],
    depends=["src/taylor_npc/common/libyaml_bridge.h"],
    extra_compile_args=["-std=c99", "-O2", "-Wall", "-Wextra"],
    optional=True,
)

#: The run file's message records assembled in C (``src/taylor_npc/archive/messages.c``,
#: loaded with ctypes by ``taylor_npc.archive.messages``); optional like the kernel:
#: without it the same bytes are assembled in Python, more slowly.
MESSAGES = Extension(
    "taylor_npc.archive._messages",
    sources=["src/taylor_npc/archive/messages.c"],
    extra_compile_args=["-std=c99", "-O2", "-Wall", "-Wextra"],
    optional=True,
)

setup(
    ext_modules=[KERNEL, LIBYAML, MESSAGES],
    packages=[*find_packages("src"), *ADAPTERS],
    package_dir={"": "src", **ADAPTERS},
    package_data={name: ["*.py", "**/*.py", "**/*.c", "**/*.h"] for name in ADAPTERS},
    exclude_package_data={name: ["**/__pycache__/*"] for name in ADAPTERS},
)
