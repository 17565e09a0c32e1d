"""Silence the lines PyBullet's C code prints ("pybullet build time" on stderr, "argv[0]=" on stdout)."""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO


@contextmanager
def quiet_output(stderr: bool = True) -> Iterator[None]:
    """Send file descriptors 1 and 2 to the null device for the block: PyBullet prints from C, past ``sys.stdout``.

    An exception raised in the block is printed after it, with both descriptors back.

    :param stderr: silence descriptor 2 too (``False``: only stdout, where panda-gym's ``argv[...]`` lines go, so that
        warnings and errors still show)
    """
    out, err = _descriptor(sys.stdout), _descriptor(sys.stderr) if stderr else None
    saved_out, saved_err = (os.dup(fd) if fd is not None else -1 for fd in (out, err))
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        if out is not None:
            os.dup2(null, out)
        if err is not None:
            os.dup2(null, err)
        yield
    finally:
        # A stop signal's handler raises where Python next checks for one (as a call returns, at a function's start,
        # at a loop's jump back). Landing in the flush, it must not leave a descriptor at the null device (the run's
        # last words, "nothing was saved", would go there): so each descriptor is put back in a block of its own
        # whose first call, with no loop or function entry before it, is the one putting it back.
        try:
            ctypes.CDLL(None).fflush(None)  # C's stdio buffers what it printed to a pipe: into the null device first
        finally:
            try:
                if out is not None:
                    os.dup2(saved_out, out)
            finally:
                if err is not None:
                    os.dup2(saved_err, err)
                for descriptor in (saved_out, saved_err, null):
                    if descriptor >= 0:
                        os.close(descriptor)


def _descriptor(stream: TextIO | None) -> int | None:
    """The stream's file descriptor, flushed; None for one without (pytest's capture, a notebook)."""
    if stream is None:
        return None
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return None
    stream.flush()
    return fd
