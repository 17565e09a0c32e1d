"""The ablation sections of docs/benchmarks.md: the paper's Table 1 arms and the reward-term ablations."""

from __future__ import annotations

import json

import matplotlib.pyplot as plt
import numpy as np
import page_kit
from jobs import KUKA_METHODS
from page_kit import (
    checkpoint_points,
    collapsed,
    converged_at,
    first_reaching,
    load_runs,
    median_or_dash,
    per_episode,
)
from tasks import split_method

from common import Summary, compare, iqm_cell, iqm_ci, percent, provenance, settings_table, table_head

#: Paper, Table 1: average test success rate (%) and convergence episode (Fig. 11).
PAPER = {"original": (43.76, 2200), "hybrid": (61.34, 1100), "ranked": (70.96, 1400), "paper": (91.27, 200)}


LABELS = {
    "original": "native −d, stock buffer (paper: original DDPG)",
    "hybrid": "paper reward, stock buffer (paper: improved reward)",
    "ranked": "native −d, ranked buffer (paper: improved pool)",
    "paper": "paper reward, ranked buffer (paper: both)",
    "potential": "hover-trap-free reward, ranked buffer",
    "her": "DDPG + HER on KukaReachGoal-v0, native −d",
    "td3": "TD3, native −d, stock buffer",
    "td3_ranked": "TD3, native −d, ranked buffer",
    "sac": "SAC, native −d, stock buffer",
}


#: The run settings a record keeps that ablation.py takes as flags.
RUN_FLAGS = ("timesteps", "eval_every", "eval_episodes", "checkpoint_episodes")


def ablation_section(answers: Summary, name: str = "ablation") -> list[str]:
    runs = load_runs(name)
    if not runs:
        return []
    meta = json.loads((page_kit.RESULTS / name / "meta.json").read_text())
    config = meta["config"]
    figure, axes = plt.subplots(2, 3, figsize=(15, 8))
    rows: list[str] = []
    final_iqm: dict[str, float] = {}
    steps_at = [c["timesteps"] for c in checkpoint_points(next(iter(runs.values()))[0])]
    for index, (method, records) in enumerate(runs.items()):
        color = f"C{index}"
        page_kit.median_band(axes[0, 0], records, label=method, color=color)
        table = np.array([[c["success_rate"] for c in checkpoint_points(r)] for r in records])
        for key, panel, scale in (("l", axes[0, 1], 1), ("r", axes[0, 2], 1), ("success", axes[1, 1], 100)):
            values = per_episode(records, key) * scale
            if len(values):
                panel.plot(np.arange(1, len(values) + 1), values, label=method, color=color)
        width = 0.8 / len(runs)
        low_q, median_q, high_q = np.percentile(table, [25, 50, 75], axis=0)
        spread = [median_q - low_q, high_q - median_q]
        axes[1, 0].bar(np.arange(3) + index * width, median_q, width, yerr=spread, capsize=2, color=color)
        convergence = [converged_at(r) for r in records]
        n_episodes = [len(r["episodes"]) for r in records]
        reached = [first_reaching(r) for r in records]
        to95 = [c.get("train_s", c["wall_s"]) for c in reached if c is not None]
        steps95 = [c["timesteps"] for c in reached if c is not None]
        collapses = sum(collapsed(r) for r in records)
        final_iqm[method] = iqm_ci(list(table[:, -1]))[0]
        paper = PAPER.get(method)
        rows.append(
            f"| {method} | {LABELS.get(method, method)} | "
            + " | ".join(f"{percent(v.mean(), 1)} ± {percent(v.std(), 1)}" for v in table.T)
            + f" | {iqm_cell(list(table[:, -1]), 1)} | {min(n_episodes)}–{max(n_episodes)} | "
            f"{median_or_dash(convergence)} | {len(to95)}/{len(records)}, "
            f"{median_or_dash(steps95)} steps, {median_or_dash(to95, '{:.0f} s')} | {collapses} | "
            f"{f'{paper[0]:.1f} % / {paper[1]}' if paper else '—'} |"
        )
    titles = [
        ("env steps", "test success, median and IQR over seeds"),
        ("training episode", "steps per episode, last-100-episode mean (Fig. 11)"),
        ("training episode", "return per episode, last-100-episode mean (Fig. 12)"),
        ("checkpoint", "test success at the checkpoints, median and IQR (Fig. 13)"),
        ("training episode", "successes in the last 100 training episodes, % (Fig. 14)"),
    ]
    for panel, (xlabel, title) in zip(axes.flat, titles, strict=False):
        panel.set_xlabel(xlabel)
        panel.set_title(title, fontsize=9)
    axes[1, 0].set_xticks(np.arange(3) + 0.4 - width / 2, [f"{s // 1000}k" for s in steps_at])
    axes[1, 2].axis("off")
    axes[1, 2].legend(*axes[0, 0].get_legend_handles_labels(), loc="center", fontsize=8, frameon=False)  # the one
    figure.tight_layout()
    figure.savefig(page_kit.IMG / f"{name}.png", dpi=100)
    plt.close(figure)
    seeds = sorted({r["seed"] for records in runs.values() for r in records})
    record = next(iter(runs.values()))[0]
    episodes = record["curve"][-1]["episodes"]
    learning_rates = ", ".join(
        sorted(
            {
                f"{r['algo']} {r.get('hyperparams', {}).get('learning_rate', 'from the YAML')}"
                for rs in runs.values()
                for r in rs
            }
        )
    )
    if name == "ablation":
        answer = ", ".join(f"`{m}` {percent(final_iqm[m])}" for m in sorted(final_iqm, key=lambda m: -final_iqm[m]))
        answers.append(
            ("Which of the paper's parts helps on KukaReach-v0 (IQM final test success)?", answer, f"Ablation ({name})")
        )
    all_records = [r for records in runs.values() for r in records]
    if any("command" not in r for r in all_records):  # records from before commands were stored: rebuilt, and said so
        # From each record's own settings: meta.json holds the last invocation's only.
        flags = sorted(
            {
                " ".join(f"--{k.replace('_', '-')} {r['config'][k]}" for k in RUN_FLAGS if k in r["config"])
                for r in all_records
            }
        )
        base = f"python benchmarks/ablation.py --name {name} --methods {' '.join(runs)} --seeds {' '.join(map(str, seeds))}"
        command = "Rebuilt from the records: " + " and ".join(f"`{base} {f}`" for f in flags)
    else:
        command = "Commands stored with the runs"
    limits = {(r.get("hyperparams", {}).get("env_kwargs") or {}).get("max_episode_steps") for r in all_records}
    return [
        f"## Ablation ({name})",
        "",
        f"{command}, then `python -m benchmarks.pages`.",
        "",
        *settings_table(
            {
                "commit (meta.json)": f"`{meta['commit']}`",
                "CPUs": meta["machine"]["cpus"],
                "stable-baselines3, torch": f"{meta['versions']['stable-baselines3']}, {meta['versions']['torch']}",
                "learning rate": learning_rates,
                "env steps": config["timesteps"],
                "training episode limit": next(iter(limits)) if len(limits) == 1 and None not in limits else "—",
                "test episode limit": config.get("test_max_steps", 1000),
                "test episodes": f"{episodes} at each checkpoint, {config['eval_episodes']} every {config['eval_every']} steps",
                "seeds": seeds,
            }
        ),
        "",
        *provenance(all_records),
        "",
        *table_head(
            f"| method | what | success @ {steps_at[0]} | @ {steps_at[1]} | @ {steps_at[2]} | IQM @ end [95 % CI] | "
            "training episodes | convergence episode (median) | runs reaching 95 %, env steps and training wall-clock to it (medians) | "
            "collapses | "
            "paper: success / convergence |"
        ),
        *rows,
        "",
        "How to read the table and the figure: [the ablation tables](reading.md#the-ablation-tables).",
        "",
        f"![ablation curves](img/{name}.png)",
        "",
    ]


#: The term-by-term study's rows: which of r2, r3, r4 are on (r1 always is), and whether the zone shaping matters.
TERM_ROWS = [
    ("r1 (distance) alone", (False, False, False), None),
    ("r1 + r2 (success bonus)", (True, False, False), None),
    ("r1 + r3 (direction)", (False, True, False), None),
    ("r1 + r4 (zones), paper shaping", (False, False, True), "paper"),
    ("r1 + r4 (zones), potential shaping", (False, False, True), "potential"),
    ("all four, paper shaping", (True, True, True), "paper"),
    ("all four, potential shaping", (True, True, True), "potential"),
]


def term_cell(method: str) -> tuple[str, float, bool]:
    """A term-study method's row label, gamma and whether it uses the ranked buffer."""
    name, kwargs = split_method(method)
    variant = KUKA_METHODS[name][1]
    on = tuple(kwargs.get(f"use_{term}", True) for term in ("sparse", "direction", "zone"))
    shaping = "paper" if variant in ("hybrid", "paper") else "potential"
    label = next(row for row, terms, rule in TERM_ROWS if terms == on and rule in (None, shaping))
    return label, float(kwargs["gamma"]), variant in ("paper", "potential")


def terms_section(name: str = "terms5") -> list[str]:
    """The term-by-term study: test success at the end per term set, gamma and buffer, each against r1 alone."""
    runs = load_runs(name)
    if not runs:
        return []
    meta = json.loads((page_kit.RESULTS / name / "meta.json").read_text())
    final = {term_cell(m): [r["curve"][-1]["success_rate"] for r in records] for m, records in runs.items()}
    columns = sorted({(gamma, ranked) for _, gamma, ranked in final})
    heads = [f"γ {gamma}, {'ranked' if ranked else 'SB3'} buffer" for gamma, ranked in columns]
    cells, tests, factors = [], [], []
    for label, _, _ in TERM_ROWS:
        row, test = [], []
        for gamma, ranked in columns:
            values = final.get((label, gamma, ranked))
            base = final.get((TERM_ROWS[0][0], gamma, ranked))
            if not values:
                row.append("—")
                test.append("—")
                continue
            row.append(
                f"{percent(np.mean(values), 1)} ± {percent(np.std(values), 1)} ({len(values)}); IQM {iqm_cell(values, 1)}"
            )
            test.append(
                "—" if label == TERM_ROWS[0][0] or not base else "{:.2f}, {:.3f}".format(*compare(values, base))
            )
        cells.append(f"| {label} | " + " | ".join(row) + " |")
        tests.append(f"| {label} | " + " | ".join(test) + " |")
        pairs = [((0.95, ranked), (0.98, ranked)) for ranked in (False, True)]
        pairs += [((gamma, True), (gamma, False)) for gamma in (0.95, 0.98)]
        found = [(final.get((label, *a)), final.get((label, *b))) for a, b in pairs]
        factors.append(
            f"| {label} | "
            + " | ".join("{:.2f}, {:.3f}".format(*compare(a, b)) if a and b else "—" for a, b in found)
            + " |"
        )
    figure, axis = plt.subplots(figsize=(12, 4.5))
    width = 0.8 / len(columns)
    for index, (gamma, ranked) in enumerate(columns):
        for position, (label, _, _) in enumerate(TERM_ROWS):
            values = final.get((label, gamma, ranked), [])
            x = position + index * width
            axis.bar(
                x,
                np.mean(values) if values else 0,
                width,
                color=f"C{index}",
                label=heads[index] if position == 0 else None,
            )
            axis.scatter([x] * len(values), values, s=8, color="k", zorder=3)
    axis.set_xticks(np.arange(len(TERM_ROWS)) + 0.4 - width / 2, [r[0] for r in TERM_ROWS], rotation=15, fontsize=8)
    axis.set_ylabel("test success at the end (dots: seeds)")
    figure.tight_layout()
    page_kit.legend_beside(figure, axis)
    figure.savefig(page_kit.IMG / f"{name}.png", dpi=100, bbox_inches="tight")
    plt.close(figure)
    config = meta["config"]
    seeds = sorted({r["seed"] for records in runs.values() for r in records})
    algo = next(iter(runs.values()))[0]["algo"]
    factor_lines = [
        *table_head(
            "| γ and buffer: P, p | γ 0.95 vs 0.98, SB3 buffer | γ 0.95 vs 0.98, ranked buffer | ranked vs SB3, γ 0.95 | ranked vs SB3, γ 0.98 |"
        ),
        *factors,
        "",
    ]
    return [
        f"## Term by term ({name})",
        "",
        f"`python benchmarks/ablation.py --name {name} --seeds {' '.join(map(str, seeds))} --timesteps "
        f"{config['timesteps']} --eval-every {config['eval_every']} --eval-episodes {config['eval_episodes']} "
        f"--checkpoint-episodes {config['checkpoint_episodes']} --methods"
        + (
            f" {' '.join(runs)}`"
            if len(runs) <= 4
            else f"` with the {len(runs)} methods `<variant>:use_sparse=false,...,gamma=<γ>` listed in "
            f"`benchmarks/results/{name}/meta.json`"
        )
        + ", then `python -m benchmarks.pages`.",
        "",
        *settings_table(
            {
                "commit (meta.json)": f"`{meta['commit']}`",
                "CPUs": meta["machine"]["cpus"],
                "algorithm": f"{algo.upper()}, `hyperparams/{algo}.yml`'s KukaReach-v0 entry",
                "tested at": f"{config['timesteps']} env steps, {config['checkpoint_episodes']} episodes per seed",
            }
        ),
        "",
        *table_head("| reward | " + " | ".join(heads) + " |"),
        *cells,
        "",
        *table_head("| against r1 alone: P, p | " + " | ".join(heads) + " |"),
        *tests,
        "",
        *(factor_lines if len(columns) > 1 else []),
        f"![term by term](img/{name}.png)",
        "",
    ]
