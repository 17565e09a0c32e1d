"""What every benchmark records next to its figures: commit, versions, machine, and where it saves."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from collections import Counter
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

RESULTS = Path(__file__).resolve().parent / "results"
PACKAGES = (
    "sb3-hybrid-ddpg",
    "stable-baselines3",
    "sbx-rl",
    "jax",
    "gymnasium",
    "pybullet",
    "torch",
    "numpy",
    "panda-gym",
    "optuna",
)


def run_metadata(root: Path = RESULTS.parents[1]) -> dict[str, Any]:
    """The commit, whether tracked files had uncommitted edits, the versions and the machine."""
    try:
        git = ["git", "-C", str(root)]
        commit = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        # Edits to tracked files not yet committed: the commit alone does not name the code that ran. What studies
        # write (results, the pages) is not code: a study running beside another would otherwise mark it dirty.
        code = ["--", ".", ":(exclude)benchmarks/results", ":(exclude)docs"]
        status = subprocess.run(
            [*git, "status", "--porcelain", "--untracked-files=no", *code], capture_output=True, text=True, check=True
        )
        dirty = bool(status.stdout.strip())
        commit_id = commit.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit_id, dirty = "unknown", False
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "commit": commit_id,
        "dirty": dirty,
        "versions": versions,
        "python": platform.python_version(),
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count()},
    }


#: The commit and versions when this benchmark started: commits made while it runs are not its code.
STARTED = run_metadata()


def save(name: str, data: dict[str, Any], figure: Any) -> Path:
    """Write ``results/<name>.json`` (with :data:`STARTED`'s commit and versions) and ``results/<name>.png``; return
    the JSON path."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps({**STARTED, **data}, indent=2) + "\n")
    figure.savefig(RESULTS / f"{name}.png", dpi=120, bbox_inches="tight")
    return path


def iqm_ci(values: list[float]) -> tuple[float, float, float]:
    """Interquartile mean over seeds (``scipy.stats.trim_mean(x, 0.25)``) with a percentile-bootstrap 95 % interval."""
    data = np.asarray(values, dtype=float)
    iqm = float(stats.trim_mean(data, 0.25))
    if np.ptp(data) == 0:  # every seed alike: the bootstrap has nothing to resample
        return iqm, iqm, iqm
    interval = stats.bootstrap(
        (data,),
        lambda x, axis=-1: stats.trim_mean(x, 0.25, axis=axis),
        vectorized=True,  # the same resamples and interval, 400x faster than one call per resample
        confidence_level=0.95,
        method="percentile",
        random_state=0,
    ).confidence_interval
    return iqm, float(interval.low), float(interval.high)


def percent(value: float, digits: int = 0) -> str:
    """A share as every page writes it: ``41 %`` (``digits`` after the point)."""
    return f"{100 * value:.{digits}f} %"


def iqm_cell(values: list[float], digits: int = 0, show: Callable[[float], str] | None = None) -> str:
    """``IQM [low, high]`` of ``values`` (:func:`iqm_ci`): the pages' one IQM cell, each figure a :func:`percent` with
    ``digits`` or written by ``show``."""
    return "{} [{}, {}]".format(*map(show or (lambda v: percent(v, digits)), iqm_ci(values)))


def count(value: float) -> str:
    """Env steps, episodes, seconds: ``12,500``."""
    return f"{value:,.0f}"


#: The significance level of every verdict on the pages (two-sided Mann-Whitney).
ALPHA = 0.05


def verdict(probability: float, p_value: float) -> str:
    """What a comparison says: "helped" or "hurt" at p < ALPHA (by the probability of improvement), else no verdict."""
    if p_value < ALPHA:
        return "helped" if probability > 0.5 else "hurt"
    return "no clear difference"


def compare(values: list[float], baseline: list[float]) -> tuple[float, float]:
    """Probability of improvement over ``baseline`` and the two-sided Mann-Whitney p-value."""
    result = stats.mannwhitneyu(values, baseline, alternative="two-sided")
    return float(result.statistic) / (len(values) * len(baseline)), float(result.pvalue)


def provenance(records: list[dict[str, Any]], earlier: str = "") -> list[str]:
    """Markdown list items: each stored command with its commit and run count; then the runs that predate them
    (``earlier``: where their commands are written down)."""
    stored = Counter((r["command"], r["commit"], r.get("dirty", False)) for r in records if "command" in r)
    lines = [
        f"- `{command}` at commit `{commit}`{' with uncommitted edits' if dirty else ''}: {n} run{'s' * (n > 1)}"
        for (command, commit, dirty), n in sorted(stored.items())
    ]
    legacy = sum("command" not in r for r in records)
    if legacy:
        lines.append(
            f"- {legacy} run{'s' * (legacy > 1)} recorded before each record stored its command"
            + (f"; their commands: {earlier}" if earlier else "")
        )
    return lines


#: The page's opening summary: (question, answer computed by the section, section heading), one row per answer; each
#: section that answers a question appends its row to the list it is given.
Summary = list[tuple[str, str, str]]


def table_head(header: str) -> list[str]:
    """A Markdown table's header row ``| a | b |`` and its separator: the pages' one table form."""
    return [header, "|" + " --- |" * (header.count("|") - 1)]


def settings_table(settings: dict[str, Any]) -> list[str]:
    """A section's settings as its records hold them, one ``| setting | value |`` row each (the prose around them is
    the hand-written page's)."""
    return [*table_head("| setting | value |"), *(f"| {key} | {value} |" for key, value in settings.items())]


def ratio_cell(row: dict[str, Any], key: str) -> str:
    """A median ratio, with its range over repeats where the run had several."""
    if key not in row:
        return "—"
    low, high = row.get(f"{key}_range", (None, None))
    return f"{row[key]:.3f}x" + (f" ({low:.2f}–{high:.2f})" if low is not None and low != high else "")
