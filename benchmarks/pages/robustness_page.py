"""docs/generated/robustness.md, docs/img/robustness.png and docs/generated/actor_latency.md from their records
(robustness.py, actor_latency.py): the pages of the arm in the world.

Per model and cell the record holds each test episode's final error, whether it entered the 5 cm ball and the
farthest it strayed over the last second; per seed this page takes the success rate, the median final error and the
hold rates at 5 cm and 2 cm, and over seeds the IQM with a bootstrap interval, P(improvement) and the Mann-Whitney
p-value against the original DDPG (``original``: -d with SB3's buffer).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from page_kit import DOCS
from records import load_evaluation
from robustness import CELLS, FACTORS, HOLD_TIME, RADII

from common import ALPHA, RESULTS, compare, count, iqm_cell, iqm_ci, percent, provenance, table_head, verdict

BASELINE = "original"
#: The shipped reach-and-hold entry (hyperparams/ddpg_kuka_hold.yml, as the study's method) and issue #44's goal for
#: it, over every held-out test episode of every seed: held 1 s within 2 cm under the realistic setting, the median
#: final error there, the success rate on the nominal env.
HOLD_METHOD = (
    "paper:use_sparse=false,use_direction=false,use_zone=false,action_cost=0.02,"
    "control_mode=ee,max_ee_step=0.005,end_on_success=false,normalize=obs"
)
GOAL = {"held_2cm_realistic": 0.95, "median_error_mm_realistic": 10.0, "success_nominal": 0.99}
#: The study's methods in the page's order, with a short label each.
LABELS = {
    "original": "−d, SB3 buffer (original DDPG)",
    "ranked": "−d + ranked (shipped entry)",
    "hybrid": "hybrid, SB3 buffer",
    "paper": "hybrid + ranked (the paper)",
    "her": "DDPG + HER (goal env)",
    "ranked:arm_preset=randomized": "−d + ranked, trained randomized",
    "ranked:arm_preset=randomized,end_on_success=false": "−d + ranked, randomized, reach and hold",
    HOLD_METHOD: "reach and hold entry (Cartesian, normalised)",
}
HELD = {name: f"held {HOLD_TIME:g} s within {name}" for name in RADII}  # the hold radii's labels
METRICS = {"success": "success", "error": "final error (mm)", **{f"hold {name}": HELD[name] for name in RADII}}


def per_seed(cell: dict[str, Any]) -> dict[str, float]:
    """One model's figures in one cell."""
    strayed = [np.inf if d is None else d for d in cell["hold_distance"]]
    return {
        "success": float(np.mean(cell["reached"])),
        "error": 1000 * float(np.median(cell["final_error"])),
        **{f"hold {name}": float(np.mean([d < radius for d in strayed])) for name, radius in RADII.items()},
    }


def load(study: str) -> tuple[dict[str, dict[str, dict[str, list[float]]]], list[dict[str, Any]]]:
    """method -> cell -> metric -> per-seed values (seed order), and the records."""
    records = [load_evaluation(p) for p in sorted((RESULTS / f"{study}_grid").glob("*.json"))]
    table: dict[str, dict[str, dict[str, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for record in sorted(records, key=lambda r: (r["method"], r["seed"])):
        for cell, figures in record["cells"].items():
            for metric, value in per_seed(figures).items():
                table[record["method"]][cell][metric].append(value)
    return table, records


def claim_table(table: dict[str, Any], methods: list[str]) -> list[str]:
    """Decision first: per cell, each method's success and hold rate at 5 cm (IQM over seeds), and the verdicts
    against the original DDPG where p < 0.05."""
    lines = [
        *table_head("| cell | " + " | ".join(LABELS.get(m, m) for m in methods) + " |"),
    ]
    for cell in CELLS:
        cells = []
        for method in methods:
            row = table[method][cell]
            text = f"{percent(iqm_ci(row['success'])[0])} / {percent(iqm_ci(row['hold 5 cm'])[0])}"
            if method != BASELINE:
                said = [
                    f"{name}: {word}"
                    for name, metric in (("success", "success"), ("held", "hold 5 cm"))
                    if (word := verdict(*compare(row[metric], table[BASELINE][cell][metric]))) != "no clear difference"
                ]
                text += f" ({'; '.join(said)})" if said else ""
            cells.append(text)
        lines.append(f"| {cell} | " + " | ".join(cells) + " |")
    return lines


def goal_lines(records: list[dict[str, Any]], method: str = HOLD_METHOD) -> list[str]:
    """The hold goal, pooled over every test episode of every seed of ``method``: measured, with a Wilson 95 %
    interval for the rates, against the goal."""
    from sb3_hybrid_ddpg.evaluation import wilson_interval

    cells = [r["cells"] for r in records if r["method"] == method]
    if not cells:
        return [f"Not measured yet: no grid record of `{method}`."]

    def pooled(cell: str, key: str) -> list[Any]:
        return [value for model in cells for value in model[cell][key]]

    held = [d is not None and d < RADII["2 cm"] for d in pooled("realistic", "hold_distance")]
    reached = pooled("nominal", "reached")
    measured = {
        "held_2cm_realistic": (float(np.mean(held)), wilson_interval(sum(held), len(held))),
        "median_error_mm_realistic": (1000 * float(np.median(pooled("realistic", "final_error"))), None),
        "success_nominal": (float(np.mean(reached)), wilson_interval(sum(reached), len(reached))),
    }
    names = {
        "held_2cm_realistic": f"{HELD['2 cm']}, realistic",
        "median_error_mm_realistic": "median final error (mm), realistic",
        "success_nominal": "success, nominal",
    }
    lines = [
        f"`{method}` ({len(cells)} seeds, {len(held)} test episodes per cell):",
        "",
        *table_head("| figure | measured | 95 % interval | goal | met |"),
    ]
    for key, (value, interval) in measured.items():
        low_is_good = key.startswith("median")
        met = value <= GOAL[key] if low_is_good else value >= GOAL[key]
        show = (lambda v: f"{v:.1f}") if low_is_good else percent
        span = "—" if interval is None else f"[{percent(interval[0])}, {percent(interval[1])}]"
        bound = f"{'≤' if low_is_good else '≥'} {show(GOAL[key])}"
        lines.append(f"| {names[key]} | {show(value)} | {span} | {bound} | {'yes' if met else 'no'} |")
    return lines


def detail_table(table: dict[str, Any], method: str) -> list[str]:
    lines = [
        *table_head("| cell | seeds | " + " | ".join(METRICS.values()) + " | P(improvement) success, held 5 cm | p |"),
    ]
    for cell in CELLS:
        row = table[method][cell]
        texts = [iqm_cell(row[metric], show=count if metric == "error" else None) for metric in METRICS]
        if method == BASELINE:
            versus = ["—", "—"]
        else:
            pairs = [compare(row[m], table[BASELINE][cell][m]) for m in ("success", "hold 5 cm")]
            versus = [", ".join(f"{pr:.2f}" for pr, _ in pairs), ", ".join(f"{pv:.3f}" for _, pv in pairs)]
        lines.append(f"| {cell} | {len(row['success'])} | " + " | ".join([*texts, *versus]) + " |")
    return lines


def plot(table: dict[str, Any], methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(2, (len(FACTORS) + 1) // 2, figsize=(15, 6), sharey=True)
    for axis, factor in zip(axes.flat, FACTORS, strict=False):
        cells = ["nominal", *(c for c in CELLS if c.startswith(f"{factor}="))]
        for method in methods:
            stats = [iqm_ci(table[method][c]["hold 5 cm"]) for c in cells]
            x = np.arange(len(cells))
            axis.plot(x, [s[0] for s in stats], marker="o", label=LABELS.get(method, method))
            axis.fill_between(x, [s[1] for s in stats], [s[2] for s in stats], alpha=0.15)
        axis.set_title(factor, fontsize=9)
        axis.set_xticks(range(len(cells)), ["0", *(c.split("=", 1)[1] for c in cells[1:])], fontsize=7)
    for axis in axes.flat[len(FACTORS) :]:
        axis.axis("off")
    axes.flat[0].set_ylabel(f"{HELD['5 cm']} (IQM, 95 % CI)")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower right", fontsize=8, frameon=False)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def latency_lines(name: str = "actor_latency") -> list[str]:
    """The actor-latency table: p50 / p99 of one call per network and way, and onnxruntime's p99 over torch's."""
    path = RESULTS / f"{name}.json"
    if not path.is_file():
        return ["Not measured yet: `python -m benchmarks.measure actor_latency`."]
    data = json.loads(path.read_text())
    ways = {"sb3_predict": "SB3 predict", "torch_forward": "torch actor forward", "onnxruntime": "onnxruntime"}
    lines = [
        *table_head(
            "| network | "
            + " | ".join(f"{label} p50 / p99 (µs)" for label in ways.values())
            + " | onnxruntime / torch p99 |"
        ),
    ]
    for network, row in data["results"].items():
        cells = [f"{row[k]['p50_us']:.0f} / {row[k]['p99_us']:.0f}" for k in ways]
        lines.append(f"| {network} | " + " | ".join(cells) + f" | {row['onnx_over_torch_p99']:.2f} |")
    machine = data["machine"]
    lines += [
        "",
        f"{data['calls']} calls x {data['repeats']} repeats each, interleaved; commit `{data['commit']}`, "
        f"versions in the record; {machine['cpus']} CPUs ({machine['processor'] or machine['platform']}).",
    ]
    return lines


def write(study: str = "robustness", docs: Path | None = None) -> Path:
    """``docs/generated/robustness.md`` and ``actor_latency.md`` (and the figure) from the records of ``study``."""
    docs = docs or DOCS
    table, records = load(study)
    methods = [m for m in LABELS if m in table] + sorted(set(table) - set(LABELS))
    seeds = ", ".join(f"{m} {len(table[m]['nominal']['success'])}" for m in methods)
    lines = [
        f"Models: {len(records)} (seeds per method: {seeds}); "
        f"{records[0]['episodes'] if records else 0} test episodes per model and cell.",
        "",
        f"### Success / {HELD['5 cm']}, per cell (IQM over seeds; verdicts against the original DDPG at p < {ALPHA})",
        "",
        *claim_table(table, methods),
        "",
        *(["![hold rate per factor and level](../img/robustness.png)", ""] if records else []),
        "### The reach-and-hold goal (issue #44), pooled over seeds",
        "",
        *goal_lines(records),
        "",
    ]
    for method in methods:
        lines += [f"### {LABELS.get(method, method)}", "", *detail_table(table, method), ""]
    lines += ["### Commands", "", *provenance(records), ""]
    out = docs / "generated" / "robustness.md"
    out.write_text("\n".join(lines))
    (docs / "generated" / "actor_latency.md").write_text("\n".join([*latency_lines(), ""]))
    if records:
        plot(table, methods, docs / "img" / "robustness.png")
    return out
