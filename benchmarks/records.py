"""The benchmarks' run records: one schema, one writer, one reader.

A record (``grid.train_curve``'s) is two files: ``<name>.json`` holds the run's settings, its ``curve`` (one test per
point), ``command``, ``commit`` and ``versions``; ``<name>.episodes.json.gz`` its training episodes, as columns
(:data:`EPISODE_KEYS`), compressed: no page shows them one by one, and they were most of the records' size in git.
:func:`load` gives the record whole again, with ``episodes`` as a list of dicts.
"""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path
from typing import Any

from sb3_hybrid_ddpg.rundir import save_json

SCHEMA = 3
#: A training episode: the env steps when it ended, its length, its success (None: the env reports none), its return
#: (None: recorded before returns were).
EPISODE_KEYS = ("t", "l", "success", "r")


def episode(steps: int, length: float, success: float | None, ret: float) -> dict[str, Any]:
    return dict(zip(EPISODE_KEYS, (steps, length, success, ret), strict=True))


def episodes_path(path: Path) -> Path:
    return path.with_name(f"{path.stem}.episodes.json.gz")


def save(path: Path, record: dict[str, Any]) -> None:
    """Write ``record`` as its two files, each atomically, the episodes first (a reader of the ``.json`` never
    finds episodes older than it); the gzip has no timestamp, so the same record gives the same bytes."""
    episodes = record.get("episodes", [])
    columns = {key: [e[key] for e in episodes] for key in EPISODE_KEYS}
    side = episodes_path(path)
    partial = side.with_name(f".{side.name}.partial")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial.write_bytes(gzip.compress(json.dumps(columns, separators=(",", ":"), allow_nan=False).encode(), mtime=0))
    os.replace(partial, side)
    save_json(path, {**{k: v for k, v in record.items() if k != "episodes"}, "schema": SCHEMA})


def load(path: Path) -> dict[str, Any]:
    record = json.loads(path.read_text())
    if record.get("schema") != SCHEMA:
        raise ValueError(f"{path} is a schema {record.get('schema', 1)} record; this code reads schema {SCHEMA}")
    columns = json.loads(gzip.decompress(episodes_path(path).read_bytes()))
    rows = zip(*(columns[key] for key in EPISODE_KEYS), strict=True)
    return {**record, "episodes": [dict(zip(EPISODE_KEYS, row, strict=True)) for row in rows]}
