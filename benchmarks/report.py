"""Write docs/benchmarks.md and its figures from the saved results: python benchmarks/report.py

Nothing in that page is typed by hand: every number comes from benchmarks/results/*.json.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from sb3_hybrid_ddpg.tuning import convergence_episode

from common import RESULTS

DOCS = Path(__file__).resolve().parents[1] / "docs"
IMG = DOCS / "img"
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
    "sac": "SAC, native −d, stock buffer",
}


def iqm_ci(values: list[float], n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Interquartile mean with a percentile-bootstrap 95 % interval over seeds."""

    def iqm(x: np.ndarray) -> float:
        x = np.sort(x)
        cut = int(np.floor(0.25 * len(x)))
        return float(np.mean(x[cut : len(x) - cut] if len(x) - 2 * cut > 0 else x))

    data = np.asarray(values)
    rng = np.random.default_rng(seed)
    boots = [iqm(rng.choice(data, size=len(data))) for _ in range(n_boot)]
    return iqm(data), float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def env_section() -> list[str]:
    path = RESULTS / "env_throughput.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    shutil.copy(RESULTS / "env_throughput.png", IMG / "env_throughput.png")
    m = data["median"]
    return [
        "## Env throughput",
        "",
        "`python benchmarks/env_throughput.py` — single process, random actions, "
        f"{data['steps']} steps per env and repeat, {len(data['repeats'])} interleaved repeats (commit `{data['commit']}`, "
        f"{data['machine']['cpus']} CPUs, pybullet {data['versions']['pybullet']}, panda-gym {data['versions']['panda-gym']}).",
        "",
        "| env | median steps/s |",
        "| --- | --- |",
        f"| `KukaReach-v0` (2 × 1/60 s physics substeps per step) | {m['kuka']:.0f} |",
        f"| panda-gym `PandaReach-v3` (20 × 1/500 s substeps) | {m['panda']:.0f} |",
        f"| Kuka `stepSimulation` only (the physical limit) | {m['kuka_physics_only']:.0f} |",
        "",
        f"Median per-repeat ratio KukaReach-v0 / PandaReach-v3: **{m['ratio']:.1f}x** (target ≥ 5x). "
        "The commanded joint motion is simulated by PyBullet's position controller, not teleported.",
        "",
        "![env throughput](img/env_throughput.png)",
        "",
    ]


def buffer_section() -> list[str]:
    path = RESULTS / "buffer_throughput.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    shutil.copy(RESULTS / "buffer_throughput.png", IMG / "buffer_throughput.png")
    lines = [
        "## Replay buffer",
        "",
        f"`python benchmarks/buffer_throughput.py` — one `add` + one `sample({data['batch_size']})` per step, "
        f"{data['steps']} steps per buffer in alternating blocks of {data['block']}, medians over blocks "
        f"(commit `{data['commit']}`). Obs dim 20, action dim 7, buffers start full.",
        "",
        "| size | n_envs | add stock → ranked (µs) | add ratio | sample stock → ranked (µs) | sample ratio | memory | full re-rank | max misplaced |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in data["results"]:
        lines.append(
            f"| {r['size']:.0e} | {r['n_envs']} | {r['stock_add_us']:.1f} → {r['ranked_add_us']:.1f} | "
            f"{r['add_ratio']:.3f}x | {r['stock_sample_us']:.0f} → {r['ranked_sample_us']:.0f} | "
            f"{r['sample_ratio']:.3f}x | {r['memory_ratio']:.4f}x | {r['rerank_ms']:.1f} ms | "
            f"{r['max_misplaced_share']:.2%} |"
        )
    lines += [
        "",
        "Targets: sample ≤ 1.15x, add ≤ 1.05x, memory ≤ +5 %. *max misplaced* is the largest share of stored "
        "transitions whose priority-set membership differed from an exact ranking at a probe between two "
        "re-rankings, with rewards drifting upwards; the bound is 2 × `rerank_fraction` (2 %): the new transitions plus "
        "as many old ones that the exact thresholds moved past. The stock buffer's own times vary by tens of percent "
        "between runs on this machine; compare ratios from one run.",
        "",
        "![buffer throughput](img/buffer_throughput.png)",
        "",
    ]
    return lines


def tune_section() -> list[str]:
    path = RESULTS / "tune_scaling.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    shutil.copy(RESULTS / "tune_scaling.png", IMG / "tune_scaling.png")
    m = data["median"]
    return [
        "## Tuning scaling",
        "",
        f"`python benchmarks/tune_scaling.py --trials-per-worker {data['trials_per_worker']} --repeats {len(data['repeats'])} "
        f"--timesteps {data['timesteps']}` — `tune` workers on one SQLite study, {data['trials_per_worker']} trials "
        f"per worker of {data['timesteps']} env steps each, {len(data['repeats'])} alternating repeats "
        f"(commit `{data['commit']}`, {data['machine']['cpus']} CPUs).",
        "",
        "| workers | finished trials / hour (median) |",
        "| --- | --- |",
        f"| 1 | {m['one_worker']:.0f} |",
        f"| 2 | {m['two_workers']:.0f} |",
        "",
        f"Median ratio: **{m['ratio']:.2f}x** (target ≥ 1.8x), **not met**. In the same run two processes of a pure-Python "
        f"loop got {m['cpu_ceiling']:.2f}x the work of one done, so the two vCPUs are not the limit by themselves; "
        "not yet investigated: memory-bandwidth contention of two torch processes, the last trial running alone, "
        "SQLite locking.",
        "",
        "![tuning scaling](img/tune_scaling.png)",
        "",
    ]


def load_runs(name: str) -> dict[str, list[dict[str, Any]]]:
    runs: dict[str, list[dict[str, Any]]] = {}
    for path in sorted((RESULTS / name).glob("*_seed*.json")):
        record = json.loads(path.read_text())
        if record.get("finished"):
            runs.setdefault(record["method"], []).append(record)
    return runs


def ablation_section(name: str = "ablation") -> list[str]:
    runs = load_runs(name)
    if not runs:
        return []
    meta = json.loads((RESULTS / name / "meta.json").read_text())
    config = meta["config"]
    figure, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    rows = []
    for method, records in runs.items():
        steps = np.array([c["timesteps"] for c in records[0]["curve"]])
        success = np.array([[c["success_rate"] for c in r["curve"]] for r in records])
        axes[0].plot(steps, success.mean(0), label=method)
        axes[0].fill_between(steps, success.mean(0) - success.std(0), success.mean(0) + success.std(0), alpha=0.2)
        lengths = [np.convolve([e[1] for e in r["episodes"]], np.ones(100) / 100, mode="valid") for r in records]
        shortest = min(len(x) for x in lengths)
        if shortest:
            axes[1].plot(np.arange(shortest) + 100, np.mean([x[:shortest] for x in lengths], axis=0), label=method)
        checkpoints = [len(steps) // 3 - 1, 2 * len(steps) // 3 - 1, len(steps) - 1]
        cells = []
        for index in checkpoints:
            values = success[:, index]
            cells.append(f"{values.mean():.0%} ± {values.std():.0%}")
        final = success[:, -1]
        iqm, low, high = iqm_ci(list(final))
        convergence = [convergence_episode([e[1] for e in r["episodes"]]) for r in records]
        to95 = [next((c["wall_s"] for c in r["curve"] if c["success_rate"] >= 0.95), None) for r in records]
        reached = [t for t in to95 if t is not None]
        collapsed = sum(1 for s in success if (s >= 0.95).any() and (s[int(np.argmax(s >= 0.95)) :] < 0.8).any())
        paper = PAPER.get(method)
        rows.append(
            f"| {method} | {LABELS.get(method, method)} | {' | '.join(cells)} | {iqm:.0%} [{low:.0%}, {high:.0%}] | "
            f"{_median_or_dash(convergence)} | {len(reached)}/{len(records)}, "
            f"{_median_or_dash(reached, '{:.0f} s')} | {collapsed} | "
            f"{f'{paper[0]:.1f} % / {paper[1]}' if paper else '—'} |"
        )
    axes[0].set_xlabel("env steps")
    axes[0].set_ylabel(f"test success ({config['eval_episodes']} episodes), mean ± std")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("training episode")
    axes[1].set_ylabel("steps per episode (100-episode mean)")
    axes[1].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(IMG / f"{name}.png", dpi=110)
    plt.close(figure)
    seeds = sorted({r["seed"] for records in runs.values() for r in records})
    third = config["timesteps"] // 3
    return [
        f"## Ablation ({name})",
        "",
        f"`python benchmarks/ablation.py --name {name} --methods {' '.join(runs)} --seeds {' '.join(map(str, seeds))} "
        f"--timesteps {config['timesteps']}` then `python benchmarks/report.py` (commit `{meta['commit']}`). "
        f"DDPG with `hyperparams/ddpg.yml`, {config['timesteps']} env steps, training episodes of at most 200 steps, "
        f"test: {config['eval_episodes']} deterministic episodes of at most 1,000 steps every {config['eval_every']} "
        f"steps. Seeds: {seeds}.",
        "",
        f"| method | what | success @ {third} | @ {2 * third} | @ {config['timesteps']} | IQM @ end [95 % CI] | "
        "convergence episode (median) | runs reaching 95 %, wall-clock to it (median) | collapses | paper: success / convergence |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        "Success: mean ± std over seeds of the test success rate at each checkpoint. Convergence episode: the first "
        "training episode after which the 100-episode mean episode length stays within 10 % of its final value. "
        "Collapses: runs that reached 95 % test success and later fell below 80 %.",
        "",
        f"![ablation curves](img/{name}.png)",
        "",
    ]


def _median_or_dash(values: list[Any], fmt: str = "{:.0f}") -> str:
    present = [v for v in values if v is not None]
    return fmt.format(float(np.median(present))) if present else "—"


def main() -> None:
    IMG.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Benchmarks",
        "",
        "Generated by `python benchmarks/report.py` from `benchmarks/results/`; every figure below comes from the "
        "command given with it. Machine noise is handled by interleaving what is compared in one run and reporting "
        "medians of ratios; RL results are over seeds.",
        "",
        *env_section(),
        *buffer_section(),
        *tune_section(),
        *ablation_section("ablation"),
        *ablation_section("buffer_sweep"),
        *ablation_section("lr_sweep"),
    ]
    (DOCS / "benchmarks.md").write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote {DOCS / 'benchmarks.md'}")


if __name__ == "__main__":
    main()
