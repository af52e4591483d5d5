"""Silencing what pybullet's C library writes straight to the process's stdout or stderr."""

from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["quiet_fd"]


@contextlib.contextmanager
def quiet_fd(fd: int):
    """Send file descriptor ``fd`` (1 stdout, 2 stderr) to the null device for the block.

    pybullet prints its build time on import and ``argv[0]=`` on connect, below Python's
    streams, so they are silenced at the descriptor level.
    """
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)
