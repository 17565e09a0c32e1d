"""The speed sections of docs/benchmarks.md: the speed screens, the matched comparison against the strongest peer, and
the SBX learning check (issues #26, #43)."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import page_kit
from page_kit import (
    first_reaching,
    load_runs,
    median_or_dash,
    median_to95,
    shipped_entry,
    to95,
)

from common import Summary, compare, count, iqm_cell, percent, provenance, table_head, verdict

#: Issue #26's screens (benchmarks/studies/speed.sh): the shipped entry's sample-efficiency levers and DDPG + HER's own
#: sweep; issue 15's earlier screens are in results/archive/.
SPEED_RUNS = ["speed_sample", "speed_peers"]


def speed_section() -> list[str]:
    """Every speed-study configuration: env steps and training wall-clock to 95 % test success, final success."""
    rows, points = [], []
    for name in SPEED_RUNS:
        for method, records in load_runs(name).items():
            reached = [first_reaching(r) for r in records]
            steps95 = [c["timesteps"] for c in reached if c is not None]
            to95 = [c["train_s"] for c in reached if c is not None]
            final = [r["curve"][-1]["success_rate"] for r in records]
            ms = [1e3 * r["curve"][-1]["train_s"] / r["curve"][-1]["timesteps"] for r in records]
            seeds = sorted(r["seed"] for r in records)
            steps = records[0]["curve"][-1]["timesteps"]
            rows.append(
                f"| {name} | `{method}` | {seeds} | {np.median(ms):.1f} | {len(to95)}/{len(records)} | "
                f"{median_or_dash(steps95)} | {median_or_dash(to95, '{:.0f} s')} | "
                f"{percent(np.mean(final), 1)} ± {percent(np.std(final), 1)} @ {steps} |"
            )
            points.append((method, name, np.median(to95) if len(to95) == len(records) else np.nan, np.mean(final)))
    if not rows:
        return []
    figure, axis = plt.subplots(figsize=(8, 4.5))
    for index, (method, name, seconds, final) in enumerate(points):
        if np.isfinite(seconds):
            axis.scatter(seconds, final, color=f"C{index % 10}", label=f"{name}: {page_kit.label(method)}")
    axis.set_xlabel("training wall-clock to 95 % test success, s (median; only where every seed got there)")
    axis.set_ylabel("final test success (mean over seeds)")
    page_kit.legend_beside(figure, axis)
    figure.tight_layout()
    figure.savefig(page_kit.IMG / "speed.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    return [
        "## Training speed (screens)",
        "",
        "The screens of `benchmarks/studies/speed.sh`, then `python -m benchmarks.pages`; how to read them:"
        " [the speed tables](reading.md#the-speed-tables).",
        "",
        *provenance(
            [r for name in SPEED_RUNS for rs in load_runs(name).values() for r in rs], "`benchmarks/studies/speed.sh`"
        ),
        "",
        *table_head(
            "| study | method | seeds | ms per env step | runs reaching 95 % | env steps to 95 % | wall-clock to 95 % | final test success |"
        ),
        *rows,
        "",
        "![speed](img/speed.png)",
        "",
    ]


#: Issue #26's comparison on held-out seeds (benchmarks/studies/speed.sh): the shipped entry is its ``ranked`` arm.
MATCHED = "speed_matched"
#: Issue #26's goals: env steps to 95 % (median) and training seconds against the fastest DDPG + HER.
STEP_GOAL, TIME_GOAL = 5000, 0.5


#: Issue #22's question, one arm of it: the shipped entry at the tuned study's gamma and buffer constants.
TUNED_GAMMA = "ranked:gamma=0.92,priority_weight=0.71298898,priority_fraction=0.30187264,drop_fraction=0.00627799"


#: Issue #43's learning check (benchmarks/studies/sbx.sh): each method with SBX beside the same method with SB3.
SBX = "sbx"


def sbx_section(answers: Summary, name: str = SBX) -> list[str]:
    """Issue #43's learning check: each method with SBX (``:backend=sbx``) beside the same method with SB3, per task:
    final test success over seeds, P(SBX > SB3), and the training seconds' ratio."""
    import generalization

    folder = page_kit.RESULTS / name
    runs = generalization.load(folder) if folder.is_dir() else {}
    rows: list[str] = []
    verdicts: list[str | None] = []
    for task, methods in runs.items():
        for method, sbx_runs in methods.items():
            plain, _, text = method.partition(":")
            rest = ",".join(item for item in text.split(",") if item != "backend=sbx")
            if rest == text:  # an SB3 run
                continue
            # Its SB3 twin with the same overrides, else the method as the studies run it (SB3, no overrides).
            base = next((m for m in (f"{plain}:{rest}" if rest else plain, plain) if m in methods), None)
            if base is None:
                continue
            sb3_runs = methods[base]
            sbx_final, sb3_final = map(lambda rs: [generalization.final(r) for r in rs], (sbx_runs, sb3_runs))
            probability, p_value = compare(sbx_final, sb3_final)
            seconds = np.median([r["curve"][-1]["train_s"] for r in sbx_runs]) / np.median(
                [r["curve"][-1]["train_s"] for r in sb3_runs]
            )
            rows.append(
                f"| {task} | `{method}` against `{base}` | {len(sb3_runs)} / {len(sbx_runs)} | "
                + " | ".join(iqm_cell(v) for v in (sb3_final, sbx_final))
                + f" | {probability:.2f} (p = {p_value:.2f}) | {verdict(probability, p_value)} | {seconds:.2f}× |"
            )
            judged = verdict(probability, p_value)
            verdicts.append(f"`{method}` on {task}: {judged}" if judged != "no clear difference" else None)
    if not rows:
        return []
    answer = page_kit.findings(verdicts)
    answers.append(("Does SBX learn what SB3 does with the package's parts?", answer, f"SBX beside SB3 ({name})"))
    records = [r for methods in runs.values() for rs in methods.values() for r in rs]
    return [
        f"## SBX beside SB3 ({name})",
        "",
        "The commands of `benchmarks/studies/sbx.sh`; how to read the table: [the SBX table](reading.md#the-sbx-table).",
        "",
        *provenance(records),
        "",
        *table_head(
            "| task | SBX method against SB3 method | seeds (SB3 / SBX) | SB3 final success | SBX final success | P(SBX > SB3) | verdict | "
            "training seconds, SBX / SB3 |"
        ),
        *rows,
        "",
    ]


def matched_section(answers: Summary, name: str = MATCHED) -> list[str]:
    """The shipped entry against matched and tuned DDPG + HER, TD3 + HER and SAC + HER, side by side: issue #26's goal
    and issue #22's gamma question, as measured."""
    found = load_runs(name)
    if "ranked" not in found:
        return []
    # The shipped entry: the arm trained with what hyperparams/ddpg.yml's KukaReach-v0 entry resolves to today.
    arm = next((m for m, rs in found.items() if rs[0].get("hyperparams") == shipped_entry("ranked")), "ranked")
    runs = {arm: found.pop(arm), **found}  # the shipped entry first: every row is compared with it
    budget = runs[arm][0]["curve"][-1]["timesteps"]
    measured: dict[str, dict[str, Any]] = {
        method: {
            "steps": [to95(r, "timesteps") for r in records],
            "seconds": [to95(r, "train_s") for r in records],
            "final": [r["curve"][-1]["success_rate"] for r in records],
            "ms": float(np.median([1e3 * r["curve"][-1]["train_s"] / budget for r in records])),
        }
        for method, records in runs.items()
    }
    shipped = measured[arm]
    rows = []
    for method, m in measured.items():
        reached = [s for s in m["steps"] if np.isfinite(s)]
        steps_iqm = iqm_cell(reached, show=count) if reached else "—"
        final = iqm_cell(m["final"], 1)
        if method == arm:
            tests = "— | —"
        else:  # fewer steps is better: P(this arm needs fewer steps than the shipped entry) = P(shipped > arm)
            fewer, p_steps = compare(shipped["steps"], m["steps"])
            better, p_final = compare(m["final"], shipped["final"])
            tests = f"{fewer:.2f} (p = {p_steps:.2g}) | {better:.2f} (p = {p_final:.2g})"
        # An arm whose stored hyperparameters are what its method's YAML entry resolves to today is that entry.
        base = method.partition(":")[0]
        mark = " (its shipped entry)" if runs[method][0].get("hyperparams") == shipped_entry(base) else ""
        rows.append(
            f"| `{method}`{mark} | {len(m['final'])} | {len(reached)}/{len(m['final'])} | {median_to95(m['steps'])} | "
            f"{steps_iqm} | {median_to95(m['seconds'], ' s')} | {m['ms']:.1f} | {final} | {tests} |"
        )
    # The goal: the fastest DDPG + HER configuration by median training seconds to 95 % (unreached seeds count as never).
    her = [m for m in measured if m.partition(":")[0] == "her"]
    best = min(her, key=lambda m: float(np.median(measured[m]["seconds"]))) if her else None
    steps_median = float(np.median(shipped["steps"]))
    within = sum(np.isfinite(shipped["steps"]))
    lines = [
        f"Goal (issue #26): the shipped entry (`{arm}`) reaches 95 % in a median {median_to95(shipped['steps'])} env "
        f"steps (goal ≤ {STEP_GOAL:,}: {'met' if steps_median <= STEP_GOAL else 'not met'}), {within} of {len(shipped['steps'])} "
        f"seeds within {budget:,} (goal: all: {'met' if within == len(shipped['steps']) else 'not met'})"
    ]
    if best:
        ratio = float(np.median(shipped["seconds"]) / np.median(measured[best]["seconds"]))
        ratio_text = f"{ratio:.2f}×" if np.isfinite(ratio) else "no ratio (a median is never)"
        lines[0] += (
            f"; the fastest DDPG + HER configuration here by median training seconds to 95 % is `{best}` "
            f"({median_to95(measured[best]['seconds'], ' s')} against the shipped entry's "
            f"{median_to95(shipped['seconds'], ' s')}: {ratio_text}, goal ≤ {TIME_GOAL}×: "
            f"{'met' if ratio <= TIME_GOAL else 'not met'})"
        )
        answers.append(
            (
                "How fast is the shipped entry against the fastest DDPG + HER, side by side (held-out seeds)?",
                f"env steps to 95 % (median): {median_to95(shipped['steps'])}; training seconds: {ratio_text} "
                f"those of `{best}`",
                f"Against the strongest peer ({name})",
            )
        )
    lines[0] += "."
    if TUNED_GAMMA in measured:
        tuned, entry = measured[TUNED_GAMMA], measured["ranked"]
        better, p_final = compare(tuned["final"], entry["final"])
        fewer_steps = float(np.median(tuned["steps"])) <= float(np.median(entry["steps"]))
        # The rule, written when one of the ten seeds had run: gamma 0.92 replaces the gamma 0.98 entry if its final
        # success is at least as likely higher as lower (P >= 0.5) and it needs no more env steps to 95 % (median).
        winner = "`γ 0.92` + tuned constants" if better >= 0.5 and fewer_steps else "the γ 0.98 entry"
        lines.append(
            f"\nIssue #22's γ question on the same seeds: γ 0.92 with the tuned buffer constants (`{TUNED_GAMMA}`) "
            f"against the γ 0.98 entry (`ranked`, as it ran), final test success P(improvement) {better:.2f} "
            f"(p = {p_final:.2g}), median env steps to 95 % {median_to95(tuned['steps'])} against "
            f"{median_to95(entry['steps'])}. Rule (P ≥ 0.5 and no more steps): {winner} wins."
        )
        answers.append(
            ("Which γ should the shipped entry use (held-out seeds)?", winner, f"Against the strongest peer ({name})")
        )
    figure, axis = plt.subplots(figsize=(8, 4.5))
    for index, (method, records) in enumerate(runs.items()):
        page_kit.median_band(axis, records, color=f"C{index}", label=method)
    axis.axhline(0.95, color="k", lw=0.6, ls=":")
    axis.set_xlabel("env steps")
    axis.set_ylabel("test success (median, IQR over seeds)")
    page_kit.legend_beside(figure, axis)
    figure.tight_layout()
    figure.savefig(page_kit.IMG / f"{name}.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    records = [r for rs in runs.values() for r in rs]
    config = records[0]["config"]
    body = [
        f"The `{name}` command of `benchmarks/studies/speed.sh`, then `python -m benchmarks.pages`. {budget:,} env steps, "
        f"{config['eval_episodes']} deterministic test episodes every {config['eval_every']} steps "
        f"({config['checkpoint_episodes']} at the checkpoints and at the end), held-out seeds "
        f"{sorted({r['seed'] for r in records})}; how to read the table: [the speed tables](reading.md#the-speed-tables).",
        "",
        *provenance(records),
        "",
        *table_head(
            "| method | seeds | reached 95 % | env steps to 95 % (median) | IQM of those reaching [95 % CI] | training "
            "s to 95 % (median) | ms per env step | final test success, IQM [95 % CI] | P(fewer steps than the shipped "
            "entry) | P(higher final success than the shipped entry) |"
        ),
        *rows,
        "",
        f"The shipped entry: `{arm}` (first row).",
        "",
        *lines,
        "",
        f"![{name}](img/{name}.png)",
        "",
    ]
    return [f"## Against the strongest peer ({name})", "", *body]
