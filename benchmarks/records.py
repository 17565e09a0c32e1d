"""The benchmarks' run records: one schema, one loader; records written before it are migrated when read.

A record (``grid.train_curve``'s) holds the run's settings, its ``curve`` (one test per point), its training
``episodes`` and, since schema 2, ``command``, ``commit`` and ``versions``. Schema 1 stored an episode as a list
``[t, l, success]`` or ``[t, l, success, r]`` (the return was added later); schema 2 as a dict with those keys.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

SCHEMA = 2
#: A training episode: the env steps when it ended, its length, its success (None: the env reports none), its return
#: (None: recorded before returns were).
EPISODE_KEYS = ("t", "l", "success", "r")


def episode(steps: int, length: float, success: float | None, ret: float) -> dict[str, Any]:
    return dict(zip(EPISODE_KEYS, (steps, length, success, ret), strict=True))


def migrate(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` in the current schema (a copy where it was older)."""
    if record.get("schema", 1) >= SCHEMA:
        return record
    episodes = [dict(zip(EPISODE_KEYS, [*e, None][:4], strict=True)) for e in record.get("episodes", [])]
    return {**record, "episodes": episodes, "schema": SCHEMA}


def load(path: Path) -> dict[str, Any]:
    return migrate(json.loads(path.read_text()))
