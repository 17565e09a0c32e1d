"""PrioritizedReplayBuffer vs SB3's ReplayBuffer (and the ranked buffer): the cost of a training step's buffer work,
interleaved in one run (issue #40's bar: PER's add + sample(256) + priority update <= 1.5x SB3's add + sample).

    python -m benchmarks.measure per_throughput [--steps 12000] [--block 1000] [--warmup 200] [--repeats 3]

The buffers start full (and wrapped) at 1e5 and 1e6 transitions (obs dim 20, action dim 7, n_envs 1 and 4: the
buffers of ``buffer_throughput.py``), the prioritized one with a random priority per transition. Each step is what
a gradient step asks of the buffer: one ``add``, one ``sample(256)`` and, for PER, one ``update_priorities`` of the
batch with new |TD errors|. Blocks of ``--block`` steps, the buffers in a random order per block, each block after
``--warmup`` untimed steps (buffer_throughput.py says why). Times are this process's CPU time (``time.process_time``),
so that other work on the machine (a study's runs) is not counted; per-step times are medians over blocks, ratios
medians over the repeats with their range.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from buffer_throughput import BATCH, filled, over_repeats, ratio_bars
from matplotlib.figure import Figure
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_hybrid_ddpg import RewardRankedReplayBuffer
from sb3_hybrid_ddpg.prioritized import PrioritizedReplayBuffer

from common import RESULTS, Summary, ratio_cell, save, table_head

TARGET = 1.5


def run_block(buffer: Any, n_steps: int, rng: np.random.Generator) -> float:
    """Microseconds per step of add + sample(256) (+ the priority update of the batch, for PER)."""
    n_envs = buffer.n_envs
    obs = rng.standard_normal((n_steps, n_envs, 20), dtype=np.float32)
    actions = rng.standard_normal((n_steps, n_envs, 7), dtype=np.float32)
    rewards = rng.standard_normal((n_steps, n_envs), dtype=np.float32)
    td_errors = rng.exponential(1.0, (n_steps, BATCH))
    dones = np.zeros(n_envs)
    infos: list[dict[str, Any]] = [{} for _ in range(n_envs)]
    prioritized = isinstance(buffer, PrioritizedReplayBuffer)
    start = time.process_time()
    for i in range(n_steps):
        buffer.add(obs[i], obs[i], actions[i], rewards[i], dones, infos)
        batch: Any = buffer.sample(BATCH)
        if prioritized:
            buffer.update_priorities(batch.indices, td_errors[i])
    return (time.process_time() - start) / max(n_steps, 1) * 1e6


def measure(size: int, n_envs: int, steps: int, block_steps: int, warmup: int) -> dict[str, float]:
    buffers: dict[str, Any] = {
        "stock": filled(ReplayBuffer, size, n_envs),
        "per": filled(PrioritizedReplayBuffer, size, n_envs),
        "ranked": filled(RewardRankedReplayBuffer, size, n_envs),
    }
    stored = size  # SB3 divides the size by n_envs: rows x envs = size
    buffers["per"].update_priorities(np.arange(stored), np.random.default_rng(0).exponential(1.0, stored))
    buffers["ranked"].sample(BATCH)  # the initial full ranking
    times: dict[str, list[float]] = {name: [] for name in buffers}
    rng, orders = np.random.default_rng(1), np.random.default_rng(2)
    for _ in range(steps // block_steps):
        for name in orders.permutation(list(buffers)):
            run_block(buffers[name], warmup, rng)
            times[name].append(run_block(buffers[name], block_steps, rng))
    row: dict[str, float] = {"size": size, "n_envs": n_envs}
    for name, values in times.items():
        row[f"{name}_step_us"] = float(np.median(values))
    for name in ("per", "ranked"):
        row[f"{name}_ratio"] = float(np.median([t / s for t, s in zip(times[name], times["stock"], strict=True)]))
    return row


def plot(results: list[dict[str, Any]]) -> Figure:
    figure, axis = plt.subplots(figsize=(7, 3.5))
    x = ratio_bars(
        axis, results, 0.3, [(-0.15, "per_ratio", "PER (+ priority update)"), (0.15, "ranked_ratio", "ranked")]
    )
    axis.axhline(TARGET, color="tab:red", linestyle="--", label=f"target {TARGET}x")
    axis.set_xticks(x, [f"{r['size']:.0e}, n_envs={r['n_envs']}" for r in results])
    axis.set_ylabel("buffer time per step / SB3's")
    axis.legend(fontsize=8, loc="upper left")
    return figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=12000)
    parser.add_argument("--block", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sizes = [(size, n_envs) for size in (100_000, 1_000_000) for n_envs in (1, 4)]
    repeats: list[list[dict[str, float]]] = [[] for _ in sizes]
    for repeat in range(args.repeats):
        for index, (size, n_envs) in enumerate(sizes):
            row = measure(size, n_envs, args.steps, args.block, args.warmup)
            repeats[index].append(row)
            print(
                f"repeat {repeat} size {size:>9,} n_envs {n_envs}: stock {row['stock_step_us']:.0f} us, PER "
                f"{row['per_step_us']:.0f} us ({row['per_ratio']:.3f}x), ranked {row['ranked_step_us']:.0f} us "
                f"({row['ranked_ratio']:.3f}x)",
                flush=True,
            )
    results = [over_repeats(rows) for rows in repeats]
    save(
        "per_throughput",
        {
            "steps": args.steps,
            "block": args.block,
            "warmup": args.warmup,
            "repeats": args.repeats,
            "batch_size": BATCH,
            "target": TARGET,
            "results": results,
            "per_repeat": repeats,
        },
        plot(results),
    )


def per_section(answers: Summary) -> list[str]:
    """PER's buffer work per training step against SB3's and the ranked buffer's (issue #40's cost bar)."""
    path = RESULTS / "per_throughput.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    lines = [
        "## Prioritized replay's cost (per_throughput)",
        "",
        f"`python -m benchmarks.measure per_throughput --steps {data['steps']} --repeats {data['repeats']}` (commit "
        f"`{data['commit']}`): per step one `add`, one `sample({data['batch_size']})` and, for PER, the batch's "
        "priority update; CPU time of the process, medians over blocks, ratios medians over the repeats (range).",
        "",
        *table_head("| size | n_envs | SB3 (µs) | PER (µs) | PER / SB3 | ranked / SB3 |"),
        *(
            f"| {r['size']:.0e} | {int(r['n_envs'])} | {r['stock_step_us']:.0f} | {r['per_step_us']:.0f} | "
            f"{ratio_cell(r, 'per_ratio')} | {ratio_cell(r, 'ranked_ratio')} |"
            for r in data["results"]
        ),
    ]
    at_million = [r["per_ratio"] for r in data["results"] if r["size"] == 1_000_000]
    met = all(ratio <= data["target"] for ratio in at_million)
    answers.append(
        (
            f"Does PER's add + sample + update cost ≤ {data['target']}× SB3's add + sample at 1e6?",
            f"{'yes' if met else 'no'}: {min(at_million):.2f}–{max(at_million):.2f}× (medians)",
            "Prioritized replay's cost (per_throughput)",
        )
    )
    return [*lines, "", "![PER throughput](img/per_throughput.png)", ""]


if __name__ == "__main__":
    main()
