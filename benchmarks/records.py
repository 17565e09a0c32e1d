"""The benchmarks' run records: one schema, one writer, one reader.

A record (``grid.train_curve``'s) is two files: ``<name>.json`` holds the run's settings, its ``curve`` (one test per
point), ``command``, ``commit`` and ``versions``; ``<name>.episodes.json.gz`` its training episodes, as columns
(:data:`EPISODE_KEYS`), compressed: no page shows them one by one, and they were most of the records' size in git.
Both are compact JSON (one line: ``python -m json.tool`` shows a record indented), for the same reason.
:func:`load` gives the record whole again, with ``episodes`` as a list of dicts. An evaluation record (the
robustness grid's, ``robustness.evaluate_model``) keeps its cells' per-episode lists the same way, in
``<name>.cells.json.gz`` (:func:`save_evaluation`, :func:`load_evaluation`).
"""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path
from typing import Any

SCHEMA = 3
#: A training episode: the env steps when it ended, its length, its success (None: the env reports none), its return
#: (None: recorded before returns were).
EPISODE_KEYS = ("t", "l", "success", "r")


def episode(steps: int, length: float, success: float | None, ret: float) -> dict[str, Any]:
    return dict(zip(EPISODE_KEYS, (steps, length, success, ret), strict=True))


def episodes_path(path: Path) -> Path:
    return path.with_name(f"{path.stem}.episodes.json.gz")


def _write(path: Path, data: Any, compress: bool = False) -> None:
    """``data`` as strict compact JSON (compressed, with no timestamp in the gzip: the same data gives the same bytes),
    atomically: a reader never finds half a file."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
    partial = path.with_name(f".{path.name}.partial")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial.write_bytes(gzip.compress(text, mtime=0) if compress else text + b"\n")
    os.replace(partial, path)


def _read(path: Path) -> dict[str, Any]:
    record = json.loads(path.read_text())
    if record.get("schema") != SCHEMA:
        raise ValueError(f"{path} is a schema {record.get('schema', 1)} record; this code reads schema {SCHEMA}")
    return record


def save(path: Path, record: dict[str, Any]) -> None:
    """Write ``record`` as its two files, each atomically, the episodes first (a reader of the ``.json`` never
    finds episodes older than it)."""
    episodes = record.get("episodes", [])
    _write(episodes_path(path), {key: [e[key] for e in episodes] for key in EPISODE_KEYS}, compress=True)
    _write(path, {**{k: v for k, v in record.items() if k != "episodes"}, "schema": SCHEMA})


def cells_path(path: Path) -> Path:
    return path.with_name(f"{path.stem}.cells.json.gz")


def save_evaluation(path: Path, record: dict[str, Any]) -> None:
    """Write an evaluation record as two files: each cell's per-episode lists compressed, then the rest."""
    cells = record["cells"]
    lists = {c: {k: v for k, v in f.items() if isinstance(v, list)} for c, f in cells.items()}
    _write(cells_path(path), lists, compress=True)
    summary = {c: {k: v for k, v in f.items() if not isinstance(v, list)} for c, f in cells.items()}
    _write(path, {**record, "cells": summary, "schema": SCHEMA})


def load_evaluation(path: Path) -> dict[str, Any]:
    record = _read(path)
    lists = json.loads(gzip.decompress(cells_path(path).read_bytes()))
    return {**record, "cells": {c: {**f, **lists[c]} for c, f in record["cells"].items()}}


def load(path: Path) -> dict[str, Any]:
    record = _read(path)
    columns = json.loads(gzip.decompress(episodes_path(path).read_bytes()))
    rows = zip(*(columns[key] for key in EPISODE_KEYS), strict=True)
    return {**record, "episodes": [dict(zip(EPISODE_KEYS, row, strict=True)) for row in rows]}
