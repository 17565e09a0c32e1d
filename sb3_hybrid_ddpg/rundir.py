"""The run folder's safety: one process at a time, and nothing touched that the run did not write.

A run claims its folder with an exclusive lock on ``.lock`` before it reads or writes anything there
(:class:`RunLock`), so that two processes started into one folder at the same moment cannot both pass the
"not empty" check. The lock is the kernel's (``flock``): a process killed with SIGKILL holds it no longer, and the
file it leaves behind marks a start that died (:func:`abandoned_start`). :func:`foreign_files` checks a folder
against the layout a run writes, at every depth, before ``--overwrite`` may replace it.
"""

from __future__ import annotations

import fcntl
import fnmatch
import json
import os
import shutil
import socket
import sys
import time
from pathlib import Path
from typing import Any

LOCK = ".lock"
#: Where an overwrite sets the old run aside until the new one is built.
REPLACED = ".replaced"
#: What a checkpoint folder holds (save_json's hidden partial file while it writes).
_CHECKPOINT: dict[str, Any] = {
    "model.zip": None,
    "replay_buffer.pkl": None,
    "vecnormalize.pkl": None,
    "episodes.json": None,
    ".*.partial": None,
}
#: What a run of ours writes: a glob per entry, None for a file, a layout for a folder.
LAYOUT: dict[str, Any] = {
    "run.json": None,
    "episodes.json": None,
    "eval.json": None,
    "model.zip": None,
    "replay_buffer.pkl": None,
    "vecnormalize.pkl": None,
    "learning_curve.png": None,
    "progress.csv": None,
    "*.monitor.csv": None,
    ".*.partial": None,
    ".*.partial.zip": None,
    LOCK: None,
    "tb": {"events.out.tfevents.*": None},
    "checkpoints": {"step_*": _CHECKPOINT, ".step_*.partial": _CHECKPOINT},
}
LAYOUT[REPLACED] = LAYOUT  # an overwrite killed half-way: the old run, as it was
#: What a start writes before ``run.json`` exists: the envs' monitor files (and the run an overwrite set aside).
_BEFORE_RUN_JSON = ("*.monitor.csv", LOCK, REPLACED)


class RunError(RuntimeError):
    """A run that cannot start or go on (nothing to resume, a finished run, a damaged checkpoint, a busy folder)."""


class RunBusyError(RunError):
    """Another process holds the run folder."""


def foreign_files(folder: Path, layout: dict[str, Any] | None = None) -> list[str]:
    """The paths below ``folder`` (relative, at any depth) that a run of ours does not write; links count as foreign."""
    found = []
    for path in sorted(folder.iterdir()):
        pattern = next((p for p in (layout or LAYOUT) if fnmatch.fnmatchcase(path.name, p)), None)
        inner = None if pattern is None else (layout or LAYOUT)[pattern]
        if pattern is None or path.is_symlink() or path.is_dir() != (inner is not None):
            found.append(path.name + ("/" if path.is_dir() and not path.is_symlink() else ""))
        elif inner is not None:
            found.extend(f"{path.name}/{name}" for name in foreign_files(path, inner))
    return found


class RunLock:
    """An exclusive claim on a run folder: :meth:`acquire` before anything in it is read, :meth:`release` at the end.

    :param folder: the run folder (it must exist)
    """

    def __init__(self, folder: Path) -> None:
        self.path = folder / LOCK
        self.fd: int | None = None
        self.stale = False  # a lock file was there, held by nobody: left by a process that was killed

    def acquire(self) -> RunLock:
        """Take the lock or raise :class:`RunBusyError` naming the holder; never waits."""
        while self.fd is None:
            existed = self.path.exists()
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise RunBusyError(
                    f"{self.path.parent} is in use by another process ({holder}): wait for it to end, or choose "
                    "another output folder"
                ) from None
            try:  # the holder before us may have unlinked the file between our open and our lock: then try again
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            self.fd, self.stale = fd, existed
            me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(me) + "\n").encode())
        return self

    def release(self) -> None:
        """Remove the lock file and let go (the file first: a process that opened it meanwhile takes it again)."""
        if self.fd is None:
            return
        self.path.unlink(missing_ok=True)
        os.close(self.fd)
        self.fd = None


def _read_holder(fd: int) -> str:
    try:
        holder = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return f"pid {holder['pid']} on {holder['host']} since {holder['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "its pid is not recorded"


def abandoned_start(folder: Path, lock: RunLock) -> list[Path] | None:
    """What a start killed before it wrote ``run.json`` left (its monitor files), or None if the folder holds more.

    Only a folder whose stale lock file says a run of ours began there, and which holds nothing but what a start
    writes before ``run.json``, counts: those files are the dead start's, and a new start may remove them.
    """
    if not lock.stale or (folder / "run.json").exists():
        return None
    entries = list(folder.iterdir())
    if not all(any(fnmatch.fnmatchcase(p.name, pattern) for pattern in _BEFORE_RUN_JSON) for p in entries):
        return None
    if (folder / REPLACED).is_dir() and foreign_files(folder / REPLACED):
        return None
    return [p for p in entries if p.name not in (LOCK, REPLACED)]


def set_aside(folder: Path) -> Path:
    """Move everything but the lock into ``.replaced`` (an overwrite's old run, until the new one is built)."""
    aside = folder / REPLACED
    if aside.exists():  # left by an overwrite that was killed before it could finish: that old run is gone anyway
        shutil.rmtree(aside)
    entries = [p for p in folder.iterdir() if p.name != LOCK]
    aside.mkdir()
    for path in entries:
        os.replace(path, aside / path.name)
    return aside


def restore(aside: Path) -> None:
    """Bring an overwrite's old run back into place."""
    for path in aside.iterdir():
        os.replace(path, aside.parent / path.name)
    aside.rmdir()


def remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def save_json(path: Path, data: Any) -> None:
    """Write strict JSON (no NaN or infinity) atomically: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    os.replace(partial, path)


def entries(out: Path) -> list[Path]:
    """What ``out`` holds besides this process's lock."""
    return [p for p in out.iterdir() if p.name != LOCK]


def check_ours(out: Path) -> None:
    """Refuse to overwrite ``out`` unless it holds a run of this package and nothing else, at any depth."""
    try:
        run = json.loads((out / "run.json").read_text())
        ours = isinstance(run, dict) and {"algo", "env_id", "status"} <= set(run)
    except (OSError, ValueError):
        ours = False
    if not ours:
        raise RunError(f"{out} holds no run of sb3-hybrid-ddpg (no run.json of ours): overwrite refused")
    foreign = foreign_files(out)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise RunError(f"{out} holds files that are not the run's ({shown}): overwrite refused")


def clear_abandoned_start(out: Path, lock: RunLock, verbose: int) -> None:
    """What a start killed before its run.json (SIGKILL, OOM) wrote is ours to clear; an overwrite's old run comes
    back."""
    leftovers = abandoned_start(out, lock)
    if leftovers is None:
        return
    for path in leftovers:
        remove(path)
    if (out / REPLACED).is_dir():
        restore(out / REPLACED)
    if verbose and leftovers:
        names = ", ".join(p.name for p in leftovers)
        print(f"removed what a start killed before it began left in {out}: {names}", file=sys.stderr)
