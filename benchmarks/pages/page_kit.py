"""What the pages of docs/ read from the studies' records: runs by study and task, their checkpoints, 95 % points and
convergence; where the pages and their figures go (``DOCS``, ``IMG``: one place, which the tests redirect)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from jobs import KUKA, job
from records import load as load_record

from sb3_hybrid_ddpg.trials import convergence_episode

from common import RESULTS, count, iqm_cell
from grid import stored_hyperparams

DOCS = Path(__file__).resolve().parents[2] / "docs"
IMG = DOCS / "img"

#: Episodes per moving window: the paper's 100-episode averages (Figs. 11, 14 and its convergence rule).
WINDOW = 100


FROZEN = RESULTS / "frozen"
FROZEN_TAG = "diagnostics-frozen"


def frozen(name: str) -> list[str]:
    """A closed diagnostic's section as its generator last wrote it, before the script and the generator were frozen
    at the tag :data:`FROZEN_TAG` (``results/frozen/<name>.md``; its figure stays in ``results/``)."""
    return [*(FROZEN / f"{name}.md").read_text().splitlines(), ""]


def copy_figures(lines: list[str], img: Path) -> None:
    """The measurements' own figures that ``lines`` show (``results/<name>.png``) into the pages' ``img`` folder;
    the training studies' figures are drawn there by their sections."""
    for figure in sorted(set(re.findall(r"\]\(img/([\w.-]+\.png)\)", "\n".join(lines)))):
        if (RESULTS / figure).is_file():
            shutil.copy(RESULTS / figure, img / figure)


def anchor(heading: str) -> str:
    """The link mkdocs' table of contents gives a ``## heading``."""
    return "#" + re.sub(r"[\s]+", "-", re.sub(r"[^\w\s-]", "", heading).strip().lower())


def load_runs(name: str) -> dict[str, list[dict[str, Any]]]:
    runs: dict[str, list[dict[str, Any]]] = {}
    for path in sorted((RESULTS / name).glob("*_seed*.json")):
        record = load_record(path)
        if record.get("finished"):
            runs.setdefault(record["method"], []).append(record)
    return runs


def checkpoint_points(record: dict[str, Any]) -> list[dict[str, Any]]:
    """The Table 1 evaluations of a run: its three checkpoints (older runs: a third, two thirds, the end)."""
    curve = record["curve"]
    if "checkpoints" in record["config"]:
        wanted = set(record["config"]["checkpoints"])
        return [c for c in curve if c["timesteps"] in wanted][-3:]
    return [curve[len(curve) // 3 - 1], curve[2 * len(curve) // 3 - 1], curve[-1]]


def first_reaching(record: dict[str, Any], level: float = 0.95) -> dict[str, Any] | None:
    return next((c for c in record["curve"] if c["success_rate"] >= level), None)


def converged_at(record: dict[str, Any]) -> int | None:
    """The convergence episode; None with under two windows of episodes or lengths settled at the episode limit."""
    lengths = [e["l"] for e in record["episodes"]]
    limit = (record.get("hyperparams", {}).get("env_kwargs") or {}).get("max_episode_steps", 1000)
    if len(lengths) < 2 * WINDOW or np.mean(lengths[-WINDOW:]) >= 0.95 * limit:
        return None
    return convergence_episode(lengths, WINDOW)


def collapsed(record: dict[str, Any]) -> bool:
    """Reached 95 % test success and later fell below 80 %."""
    rates = [c["success_rate"] for c in record["curve"]]
    first = next((i for i, r in enumerate(rates) if r >= 0.95), None)
    return first is not None and min(rates[first:]) < 0.8


def per_episode(runs: list[dict[str, Any]], key: str, window: int = WINDOW) -> np.ndarray:
    """Mean over seeds of a training-episode column, averaged over the last ``window`` episodes (fewer at
    the start), cut to the shortest seed."""
    series = []
    for record in runs:
        x = np.array([e[key] for e in record["episodes"] if e[key] is not None], dtype=float)  # older runs: no returns
        sums = np.cumsum(x)
        sums[window:] -= sums[:-window].copy()  # a sum over the last ``window`` episodes
        series.append(sums / np.minimum(np.arange(1, len(x) + 1), window))
    shortest = min(len(x) for x in series)
    return np.mean([x[:shortest] for x in series], axis=0)


def to95(record: dict[str, Any], key: str) -> float:
    """Env steps (``timesteps``) or training seconds (``train_s``) to the first test at ≥ 95 %; inf: not reached."""
    first = first_reaching(record)
    return float(first[key]) if first else np.inf


def median_to95(values: list[float], unit: str = "") -> str:
    median = float(np.median(values))
    return f"{median:,.0f}{unit}" if np.isfinite(median) else "not reached by half"


def shipped_entry(method: str) -> dict[str, Any]:
    """The hyperparameters a method trains with today (its YAML entry), as a record stores them."""
    return stored_hyperparams(job(KUKA, method, 0)["hyperparams"])


def task_runs(name: str) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """(task, method) -> finished records of a study: its own records (the task: their env id) and its task folders'
    (``benchmarks/run.py --task``)."""
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for path in [*sorted((RESULTS / name).glob("*_seed*.json")), *sorted((RESULTS / name).glob("*/*_seed*.json"))]:
        record = load_record(path)
        if record.get("finished"):
            runs.setdefault((record.get("task") or record["env_id"], record["method"]), []).append(record)
    return runs


def reach_cells(records: list[dict[str, Any]]) -> str:
    """The cells ``seeds | reached 95 % | env steps to 95 % (median) | IQM [CI] | final success IQM [CI]`` of a method's
    runs (the steps' IQM only when every run got there)."""
    steps = [to95(r, "timesteps") for r in records]
    reached = [v for v in steps if np.isfinite(v)]
    steps_iqm = iqm_cell(reached, show=count) if len(reached) == len(steps) else "—"
    final = iqm_cell([r["curve"][-1]["success_rate"] for r in records], 1)
    return f"{len(records)} | {len(reached)}/{len(records)} | {median_to95(steps)} | {steps_iqm} | {final}"


def median_or_dash(values: list[Any], fmt: str = "{:.0f}") -> str:
    present = [v for v in values if v is not None]
    return fmt.format(float(np.median(present))) if present else "—"


def label(method: str) -> str:
    """A method as a figure's legend names it: the long numbers of its overrides to 3 significant digits
    (``ranked:priority_weight=0.71298898`` -> ``ranked:priority_weight=0.713``)."""
    return re.sub(r"\d+\.\d{4,}", lambda number: f"{float(number.group()):.3g}", method)


def median_band(axis: Any, records: list[dict[str, Any]], key: str = "success_rate", **style: Any) -> None:
    """One learning curve as every page draws it: the median over the runs ``records`` of their tests' ``key`` with the
    interquartile band, at every step any run was tested; a run not tested at a step is left out there."""
    steps = sorted({c["timesteps"] for r in records for c in r["curve"]})
    tested = [{c["timesteps"]: c[key] for c in r["curve"]} for r in records]
    curves = np.array([[at.get(step, np.nan) for step in steps] for at in tested], dtype=float)
    low, median, high = np.nanpercentile(curves, [25, 50, 75], axis=0)
    if "label" in style:
        style["label"] = label(style["label"])
    (line,) = axis.plot(steps, median, **style)
    axis.fill_between(steps, low, high, color=line.get_color(), alpha=0.15)


def legend_beside(figure: Any, axis: Any) -> None:
    """The figure's one legend, right of the plots and off the data (``axis``'s entries)."""
    handles, labels = axis.get_legend_handles_labels()
    figure.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.0, 0.95), fontsize=7, frameon=False)


def findings(judged: list[str | None]) -> str:
    """A question's answer on the summary table: each comparison that helped or hurt (its line in ``judged``), then
    how many showed no clear difference (None)."""
    found = [line for line in judged if line is not None]
    if not found:
        return f"no clear difference in any of the {len(judged)} comparisons"
    others = len(judged) - len(found)
    if others:
        found.append(f"no clear difference in the other {others} of {len(judged)} comparisons")
    return "; ".join(found)


def advice(by_verdict: dict[str, list[str]]) -> str:
    """A plain-language reading of one part's verdicts over the tasks (``verdict -> [task]``)."""
    helped, hurt = by_verdict.get("helped", []), by_verdict.get("hurt", [])
    if helped and not hurt:  # named, not generalised to a reward type: a like task elsewhere may show no difference
        elsewhere = "; elsewhere here it made no clear difference" if "no clear difference" in by_verdict else ""
        return f"use it on tasks like {', '.join(helped)}{elsewhere}"
    if hurt and not helped:
        return "leave it out: it only hurt where it made a difference"
    if helped and hurt:
        return "it depends on the task: measure it on yours"
    return "no task here gives a measured reason to add it"


#: A verdict as the part x task matrices write it.
SHORT = {"helped": "helped", "hurt": "hurt", "no clear difference": "≈"}
