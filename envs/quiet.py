"""Silence the lines PyBullet's C code prints ("pybullet build time" on stderr, "argv[0]=" on stdout)."""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import TextIO


@contextmanager
def quiet_output(stderr: bool = True) -> Iterator[None]:
    """Send file descriptors 1 and 2 to the null device for the block: PyBullet prints from C, past ``sys.stdout``.

    An exception raised in the block is printed after it, with both descriptors back.

    :param stderr: silence descriptor 2 too (``False``: only stdout, where panda-gym's ``argv[...]`` lines go, so that
        warnings and errors still show)
    """
    with ExitStack() as stack:
        for stream in (sys.stdout, sys.stderr) if stderr else (sys.stdout,):
            stack.enter_context(_to_null(stream))
        yield


@contextmanager
def _to_null(stream: TextIO) -> Iterator[None]:
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):  # pytest's capture or a notebook: no real descriptor
        yield
        return
    stream.flush()
    saved, null = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
        yield
    finally:
        # C's stdio buffers what it printed when the stream is a pipe: flush it into the null device first.
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, fd)
        os.close(saved)
        os.close(null)
