"""Opening the files a command reads: a FIFO, a device or a folder is refused before any
read (issue 24), a regular file is read, a file over a limit is refused before reading."""

from __future__ import annotations

import os
import socket

import pytest

from taylor_npc.common.files import (FileTooLarge, NotARegularFile, file_kind, open_regular,
                                     read_regular)


def test_a_regular_file_is_read(tmp_path):
    p = tmp_path / "a.yaml"
    p.write_bytes(b"a: 1\n")
    with open_regular(p) as f:
        assert f.read() == b"a: 1\n"
    assert read_regular(p, limit=5) == b"a: 1\n"


def test_a_fifo_is_refused_without_a_writer(tmp_path, no_hang):
    fifo = tmp_path / "study.yaml"
    os.mkfifo(fifo)
    with pytest.raises(NotARegularFile) as exc:
        read_regular(fifo)
    assert exc.value.strerror == "a FIFO (named pipe), not a regular file"
    assert exc.value.filename == str(fifo)


def test_devices_folders_and_sockets_are_refused(tmp_path, no_hang):
    with pytest.raises(NotARegularFile, match="a character device"):
        read_regular("/dev/zero", limit=10)
    with pytest.raises(NotARegularFile, match="a folder"):
        open_regular(tmp_path)
    sock_path = tmp_path / "s"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(sock_path))
        with pytest.raises(NotARegularFile, match="a socket"):
            open_regular(sock_path)
    assert file_kind(os.stat(tmp_path).st_mode) == "a folder"
    assert file_kind(os.stat("/dev/null").st_mode) == "a character device"


def test_a_fifo_swapped_in_after_the_stat_is_refused_by_fstat(tmp_path, monkeypatch, no_hang):
    """The race: the path was a regular file at ``stat``, a FIFO at ``open``."""
    regular, fifo = tmp_path / "r", tmp_path / "f"
    regular.write_text("x")
    os.mkfifo(fifo)
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda p, *a, **k: real_stat(regular))
    with pytest.raises(NotARegularFile, match="a FIFO"):
        open_regular(fifo)


def test_a_file_over_the_limit_is_refused_before_reading(tmp_path):
    p = tmp_path / "big"
    with open(p, "wb") as f:
        f.truncate(1001)
    with pytest.raises(FileTooLarge) as exc:
        read_regular(p, limit=1000)
    assert (exc.value.size, exc.value.limit) == (1001, 1000)
    assert exc.value.strerror == "file is 1001 bytes, the limit is 1000"
    with pytest.raises(FileNotFoundError):
        read_regular(tmp_path / "missing")
