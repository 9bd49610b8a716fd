"""Where the package's optional compiled libraries are.

The master loop (``cosim/_kernel``), the run files' record assembler
(``archive/_messages``) and the YAML helpers (``common/_libyaml``) are plain C libraries
that setup.py builds as extensions, loaded with ctypes; each is optional (the package
installs and runs without it, more slowly).
"""

from __future__ import annotations

import importlib.machinery
from pathlib import Path

__all__ = ["built_extension"]


def built_extension(module_file: str, stem: str) -> Path | None:
    """The library ``<stem><extension suffix>`` built beside ``module_file`` (a module's
    ``__file__``), or None when it was not built."""
    here = Path(module_file).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = here / f"{stem}{suffix}"
        if path.is_file():
            return path
    return None
