"""Packaging beyond pyproject.toml: the FMU adapters ship inside the wheel.

``fmu_src/`` and ``plants/`` stay the one copy of the adapters in the repository; the
wheel carries them (and ``native/``, whose FMI glue the export library compiles) as
package data ``taylor_npc/fmi/adapters/{fmu_src,plants,native}/`` so that
``taylor-npc build-fmus`` works from an installed package (see
``taylor_npc.fmi.build.adapter_root``). Everything else is in pyproject.toml.
"""
from pathlib import Path

from setuptools import find_packages, setup

#: package name -> folder, for fmu_src/, plants/, native/ (the FMI glue the export library
#: compiles, native/src/fmi2.c, and its headers) and each folder below them (fmu_src/export
#: holds boot.py: a folder of data files that setuptools must be told is a package)
ADAPTERS = {
    "taylor_npc.fmi.adapters." + ".".join(d.parts): d.as_posix()
    for top in ("fmu_src", "plants", "native")
    for d in [Path(top), *sorted(p for p in Path(top).rglob("*") if p.is_dir())]
    if "__pycache__" not in d.parts
}

setup(
    packages=[*find_packages("src"), *ADAPTERS],
    package_dir={"": "src", **ADAPTERS},
    package_data={name: ["*.py", "**/*.py", "**/*.c", "**/*.h"] for name in ADAPTERS},
    exclude_package_data={name: ["**/__pycache__/*"] for name in ADAPTERS},
)
