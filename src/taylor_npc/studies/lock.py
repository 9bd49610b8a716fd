"""The lock on a study's output folder, so that two runners never share one."""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path
from typing import Any

from ..common.processes import start_time as _start_time
from .errors import StudyDirError

__all__ = ["OutputLock"]


class OutputLock:
    """Exclusive lock on an output folder, so that two runners never share one.

    ``DIR/.lock`` holds ``flock`` for as long as the runner lives, and says who holds
    it: host, pid and that process's start time. When the lock is held but its recorded
    owner is gone (a process left behind by a runner that was killed), the lock file is
    replaced by a new one, which the orphan does not hold: the folder is taken over.
    """

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / ".lock"
        for _ in range(5):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = self._owner(fd)
                # A runner that has just taken the lock writes its record right after;
                # look again for a moment before taking a held lock from a dead owner.
                for _ in range(5):
                    if owner is None or not self._gone(owner):
                        break
                    time.sleep(0.05)
                    owner = self._owner(fd)
                os.close(fd)
                if owner is None or not self._gone(owner):
                    who = (f" (pid {owner['pid']} on {owner['host']})" if owner else "")
                    raise StudyDirError(f"{out_dir} is in use by another taylor-npc run{who}") from None
                self._replace()
                continue
            if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                os.close(fd)  # replaced by another runner taking over meanwhile: retry
                continue
            self.fd = fd
            me = {"host": os.uname().nodename, "pid": os.getpid(),
                  "start": _start_time(os.getpid())}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
            return
        raise StudyDirError(f"{out_dir}: could not take the lock {self.path}")

    @staticmethod
    def _owner(fd: int) -> dict[str, Any] | None:
        try:
            rec = json.loads(os.pread(fd, 4096, 0).decode() or "null")
            return rec if isinstance(rec, dict) and "pid" in rec else None
        except (ValueError, OSError):
            return None

    @staticmethod
    def _gone(owner: dict[str, Any]) -> bool:
        if owner.get("host") != os.uname().nodename:
            return False  # another machine's process: cannot tell, so it is alive
        try:
            started = _start_time(int(owner["pid"]))
        except (TypeError, ValueError):
            return False
        return started is None or started != owner.get("start")

    def _replace(self) -> None:
        tmp = self.path.with_name(f".lock.{os.getpid()}")
        tmp.write_text("")
        os.replace(tmp, self.path)

    def release(self) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


