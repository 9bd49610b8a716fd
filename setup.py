"""Packaging beyond pyproject.toml: the FMU adapters ship inside the wheel.

``fmu_src/`` and ``plants/`` stay the one copy of the adapters in the repository; the
wheel carries them as package data ``taylor_npc/fmi/adapters/{fmu_src,plants}/`` so that
``taylor-npc build-fmus`` works from an installed package (see
``taylor_npc.fmi.build.adapter_root``). Everything else is in pyproject.toml.
"""
from setuptools import find_packages, setup

ADAPTERS = {
    "taylor_npc.fmi.adapters.fmu_src": "fmu_src",
    "taylor_npc.fmi.adapters.plants": "plants",
}

setup(
    packages=[*find_packages("src"), *ADAPTERS],
    package_dir={"": "src", **ADAPTERS},
    package_data={name: ["*.py", "**/*.py", "**/*.c", "**/*.h"] for name in ADAPTERS},
    exclude_package_data={name: ["**/__pycache__/*"] for name in ADAPTERS},
)
