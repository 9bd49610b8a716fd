"""The errors a study run raises that are not a run's own result."""

from __future__ import annotations

__all__ = ["StudyDirError", "ExecutorError", "StorageError"]


class StudyDirError(Exception):
    """The output folder cannot be used (locked by another runner, not a folder)."""


class ExecutorError(Exception):
    """The executor cannot be used (a Dask scheduler that does not answer)."""


class StorageError(Exception):
    """Writing to the output folder failed (disk full, read-only, ...): one line naming
    the path and the OS error. Runs not written stay pending; a rerun completes them."""
