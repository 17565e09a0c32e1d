"""RewardRankedReplayBuffer vs SB3's ReplayBuffer: add/sample cost and memory, interleaved in one run.

    python -m benchmarks.measure buffer_throughput [--steps 24000] [--block 1000] [--warmup 200] [--repeats 3]

The buffers start full (and wrapped) at 1e5 and 1e6 transitions (obs dim 20, action dim 7), with n_envs 1 and 4, then
run one ``add`` + one ``sample(256)`` per step (and blocks of adds alone), in blocks of ``--block`` steps after
``--warmup`` untimed ones, all buffers in a random order per block, beside the controls *twin*, *busy* and *no copy*
(:class:`BusyReplayBuffer`, :class:`NoCopyReplayBuffer`). What each column and control reads, and why the warm-up:
docs/reading.md, "The replay buffer tables". Rewards drift upwards over the run, the worst case for stale ranking
thresholds. Per-call times are medians over blocks; the figures medians over ``--repeats``, with their range.
"""

from __future__ import annotations

import argparse
import importlib
import io
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch as th
from gymnasium import spaces
from matplotlib.figure import Figure
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hybrid_ddpg import RewardRankedReplayBuffer
from sb3_hybrid_ddpg.ranking import PRIORITY

from common import RESULTS, Summary, ratio_cell, save, table_head

OBS = spaces.Box(-np.inf, np.inf, (20,), np.float32)
ACT = spaces.Box(-1, 1, (7,), np.float32)
BATCH = 256


class NoCopyReplayBuffer(ReplayBuffer):
    """SB3's buffer converting its batches as the ranked buffer does: fancy indexing made them fresh arrays."""

    def to_torch(self, array: np.ndarray, copy: bool = False) -> th.Tensor:
        return super().to_torch(array, copy=copy)


class BusyReplayBuffer(ReplayBuffer):
    """The control for extra work in ``sample``: SB3's buffer, two unrelated random draws before each sample."""

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        np.random.random(batch_size), np.random.random(batch_size)  # noqa: NPY002 (the global stream, as the ranked buffer draws)
        return super().sample(batch_size, env)


def filled(cls: type[ReplayBuffer], size: int, n_envs: int) -> ReplayBuffer:
    buffer = cls(size, OBS, ACT, device="cpu", n_envs=n_envs)
    rng = np.random.default_rng(0)
    for name in ("observations", "next_observations", "actions", "rewards"):
        array = getattr(buffer, name)
        array[:] = rng.standard_normal(array.shape, dtype=np.float32)
    buffer.full, buffer.pos = True, 0  # the first sample of the ranked buffer ranks everything
    return buffer


def run_block(
    buffer: ReplayBuffer, n_steps: int, step0: int, rng: np.random.Generator, sample: bool = True
) -> tuple[float, float]:
    n_envs = buffer.n_envs
    obs = rng.standard_normal((n_steps, n_envs, 20), dtype=np.float32)
    actions = rng.standard_normal((n_steps, n_envs, 7), dtype=np.float32)
    # Upward drift: later transitions earn more, as a learning agent's do.
    rewards = rng.standard_normal((n_steps, n_envs), dtype=np.float32) + 1e-4 * (step0 + np.arange(n_steps))[:, None]
    dones = np.zeros(n_envs)
    infos: list[dict[str, Any]] = [{} for _ in range(n_envs)]
    add_time = sample_time = 0.0
    for i in range(n_steps):
        start = time.perf_counter()
        buffer.add(obs[i], obs[i], actions[i], rewards[i], dones, infos)
        middle = time.perf_counter()
        if sample:
            buffer.sample(BATCH)
        sample_time += time.perf_counter() - middle
        add_time += middle - start
    return add_time / max(n_steps, 1) * 1e6, sample_time / max(n_steps, 1) * 1e6


def memory(buffer: ReplayBuffer) -> int:
    return sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray))


def misplaced_share(buffer: RewardRankedReplayBuffer) -> float:
    """Share of stored transitions whose priority-set membership differs from an exact ranking now."""
    rewards = buffer.rewards.ravel()
    n_keep = rewards.size - int(buffer.drop_fraction * rewards.size)
    n_priority = round(buffer.priority_fraction * n_keep)
    exact = np.zeros(rewards.size, bool)
    exact[np.argpartition(-rewards, n_priority - 1)[:n_priority]] = True
    return float(np.mean(exact != (buffer.tiers.ravel() == PRIORITY)))


def measure(
    size: int, n_envs: int, steps: int, block_steps: int, warmup: int, reference: type | None = None
) -> dict[str, float]:
    """One interleaved measurement of the five buffers at one size (six with ``reference``, the ranked buffer of
    another commit: ``reference_*`` ratios are this commit's against it)."""
    stock = filled(ReplayBuffer, size, n_envs)
    ranked: Any = filled(RewardRankedReplayBuffer, size, n_envs)
    twin = filled(ReplayBuffer, size, n_envs)
    busy = filled(BusyReplayBuffer, size, n_envs)
    no_copy = filled(NoCopyReplayBuffer, size, n_envs)
    ranked.sample(BATCH)  # the initial full ranking, timed separately
    start = time.perf_counter()
    ranked._rerank()
    rerank_ms = (time.perf_counter() - start) * 1e3
    buffers = {"stock": stock, "ranked": ranked, "twin": twin, "busy": busy, "no_copy": no_copy}
    if reference is not None:
        buffers["reference"] = filled(reference, size, n_envs)
        buffers["reference"].sample(BATCH)
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in buffers}
    adds_alone: dict[str, list[float]] = {name: [] for name in buffers}
    rng = np.random.default_rng(1)
    misplaced = []
    orders = np.random.default_rng(2)
    for block in range(steps // block_steps):
        order = orders.permutation(list(buffers))
        step0 = block * block_steps
        for name in order:
            run_block(buffers[name], warmup, step0, rng)
            times[name].append(run_block(buffers[name], block_steps, step0, rng))
        # add without the interleaved sample: what the sample's memory traffic does to the next add
        for name in order:
            run_block(buffers[name], warmup, step0, rng, sample=False)
            adds_alone[name].append(run_block(buffers[name], block_steps // 4, step0, rng, sample=False)[0])
        # Staleness peaks just before a re-ranking: probe at a step count that is not a multiple of it.
        run_block(ranked, 137, step0, rng)
        misplaced.append(misplaced_share(ranked))
    row = {
        "size": size,
        "n_envs": n_envs,
        "rerank_ms": rerank_ms,
        "max_misplaced_share": max(misplaced),
        "memory_ratio": memory(ranked) / memory(stock),
    }
    for name in times:
        row[f"{name}_add_us"] = float(np.median([t[0] for t in times[name]]))
        row[f"{name}_sample_us"] = float(np.median([t[1] for t in times[name]]))
    for prefix, name, base in (
        ("", "ranked", "stock"),
        ("twin_", "twin", "stock"),
        ("busy_", "busy", "stock"),
        ("no_copy_", "no_copy", "stock"),
        ("ranking_", "ranked", "no_copy"),
        *([("reference_", "ranked", "reference")] if reference is not None else []),
    ):
        ratios = {
            "add_ratio": [r[0] / s[0] for r, s in zip(times[name], times[base], strict=True)],
            "sample_ratio": [r[1] / s[1] for r, s in zip(times[name], times[base], strict=True)],
            "add_alone_ratio": [r / s for r, s in zip(adds_alone[name], adds_alone[base], strict=True)],
            "step_ratio": [sum(r) / sum(s) for r, s in zip(times[name], times[base], strict=True)],
        }
        row.update({prefix + key: float(np.median(values)) for key, values in ratios.items()})
    return row


def reference_buffer(ref: str) -> type:
    """``RewardRankedReplayBuffer`` as the package was at git ``ref``: its tree, extracted under another package name
    (so that it imports its own modules, not today's), imported beside today's."""
    root = Path(__file__).resolve().parents[2]
    commit = subprocess.run(["git", "rev-parse", "--short", ref], cwd=root, capture_output=True, text=True, check=True)
    name = f"sb3_hybrid_ddpg_at_{commit.stdout.strip()}"
    folder = Path(tempfile.mkdtemp())
    archive = subprocess.run(["git", "archive", ref, "sb3_hybrid_ddpg"], cwd=root, capture_output=True, check=True)
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(folder, filter="data")
    (folder / "sb3_hybrid_ddpg").rename(folder / name)
    sys.path.insert(0, str(folder))
    return importlib.import_module(f"{name}.buffers").RewardRankedReplayBuffer


def over_repeats(rows: list[dict[str, float]]) -> dict[str, Any]:
    """One size's figures over the repeats: the median of each, the range of each ratio, the size as it was."""
    summary: dict[str, Any] = {key: float(np.median([r[key] for r in rows])) for key in rows[0]}
    summary.update({f"{k}_range": [min(r[k] for r in rows), max(r[k] for r in rows)] for k in rows[0] if "ratio" in k})
    return {**summary, "size": rows[0]["size"], "n_envs": rows[0]["n_envs"]}


def ratio_bars(axis: Any, results: list[dict[str, Any]], width: float, bars: list[tuple[float, str, str]]) -> Any:
    """Per size, a bar per ``(offset, key, label)``: the median ratio over repeats with their range; returns x."""
    x = np.arange(len(results))
    for offset, key, label in bars:
        values = np.array([r[key] for r in results])
        spread = np.abs(np.array([r[f"{key}_range"] for r in results]).T - values)
        axis.bar(x + offset, values, width, yerr=spread, capsize=2, label=label)
    return x


def plot(results: list[dict[str, Any]]) -> Figure:
    """The ratios per size, medians over repeats with their range."""
    figure, axis = plt.subplots(figsize=(8, 4))
    labels = [f"{r['size']:.0e}\nn_envs={r['n_envs']}" for r in results]
    bars = [
        (-0.32, "twin_add_ratio", "add, stock twin (identical code)"),
        (-0.16, "add_alone_ratio", "add, adds alone"),
        (0.0, "add_ratio", "add, between samples"),
        (0.16, "sample_ratio", "sample(256)"),
        (0.32, "ranking_sample_ratio", "sample, the ranking alone (vs stock without the copy)"),
    ]
    x = ratio_bars(axis, results, 0.16, bars)
    axis.axhline(1.15, color="tab:orange", linestyle="--", label="sample target 1.15x")
    axis.axhline(1.05, color="tab:blue", linestyle=":", label="add target 1.05x")
    axis.set_xticks(x, labels)
    axis.set_ylabel("/ stock time per call (median, range over repeats)")
    axis.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    return figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=24000)
    parser.add_argument("--block", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=200, help="untimed steps at the start of every block")
    parser.add_argument("--repeats", type=int, default=3, help="whole measurements, all sizes in turn")
    parser.add_argument(
        "--against", metavar="REF", help="also time the ranked buffer of git REF (before/after a change), interleaved"
    )
    args = parser.parse_args()
    reference = reference_buffer(args.against) if args.against else None
    sizes = [(size, n_envs) for size in (100_000, 1_000_000) for n_envs in (1, 4)]
    repeats: list[list[dict[str, float]]] = [[] for _ in sizes]
    for repeat in range(args.repeats):
        for index, (size, n_envs) in enumerate(sizes):
            row = measure(size, n_envs, args.steps, args.block, args.warmup, reference)
            repeats[index].append(row)
            print(
                f"repeat {repeat} size {size:>9,} n_envs {n_envs}: add {row['stock_add_us']:.1f} -> "
                f"{row['ranked_add_us']:.1f} us ({row['add_ratio']:.3f}x), sample {row['stock_sample_us']:.1f} -> "
                f"{row['ranked_sample_us']:.1f} us ({row['sample_ratio']:.3f}x), add + sample {row['step_ratio']:.3f}x, "
                f"add alone {row['add_alone_ratio']:.3f}x (twin stock: add {row['twin_add_ratio']:.3f}x, sample "
                f"{row['twin_sample_ratio']:.3f}x, add alone {row['twin_add_alone_ratio']:.3f}x; busy: add "
                f"{row['busy_add_ratio']:.3f}x, sample {row['busy_sample_ratio']:.3f}x; no copy: sample "
                f"{row['no_copy_sample_ratio']:.3f}x; ranking alone: add {row['ranking_add_ratio']:.3f}x, sample "
                f"{row['ranking_sample_ratio']:.3f}x), "
                f"memory {row['memory_ratio']:.4f}x, full re-rank {row['rerank_ms']:.1f} ms, "
                f"max misplaced {row['max_misplaced_share']:.4%}"
                + (
                    f"; against {args.against}: add {row['reference_add_ratio']:.3f}x, sample "
                    f"{row['reference_sample_ratio']:.3f}x, add + sample {row['reference_step_ratio']:.3f}x"
                    if reference
                    else ""
                ),
                flush=True,
            )
    # Per size: the median over repeats of every figure, and the range of the ratios.
    results = []
    for rows in repeats:
        results.append({**over_repeats(rows), "max_misplaced_share": max(r["max_misplaced_share"] for r in rows)})
    save(
        f"buffer_throughput_against_{args.against}" if args.against else "buffer_throughput",
        {
            "against": args.against,
            "steps": args.steps,
            "block": args.block,
            "warmup": args.warmup,
            "repeats": args.repeats,
            "batch_size": BATCH,
            "results": results,
            "per_repeat": repeats,
        },
        plot(results),
    )


def buffer_section(answers: Summary) -> list[str]:
    path = RESULTS / "buffer_throughput.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    lines = [
        "## Replay buffer",
        "",
        f"`python -m benchmarks.measure buffer_throughput` — one `add` + one `sample({data['batch_size']})` per step, "
        f"{data['steps']} steps per buffer in blocks of {data['block']} after {data.get('warmup', 0)} untimed "
        "steps each, medians over blocks; "
        f"{data.get('repeats', 1)} repeat(s) of the whole measurement: medians over them, their range in brackets "
        f"(commit `{data['commit']}`). Obs dim 20, action dim 7, buffers start full.",
        "",
        *table_head(
            "| size | n_envs | add stock → ranked (µs) | add, between samples | add, adds alone | "
            "sample stock → ranked (µs) | sample | add + sample | memory | full re-rank | max misplaced |"
        ),
    ]
    controls = [
        "",
        "The controls, at the same sizes (ratios against the stock buffer, explained below):",
        "",
        *table_head(
            "| size | n_envs | ranking alone: sample / add | twin stock: add / add alone / sample | busy stock: add / sample |"
        ),
    ]
    for r in data["results"]:
        size = f"| {r['size']:.0e} | {int(r['n_envs'])} |"
        lines.append(
            f"{size} {r['stock_add_us']:.1f} → {r['ranked_add_us']:.1f} | "
            f"{ratio_cell(r, 'add_ratio')} | {ratio_cell(r, 'add_alone_ratio')} | "
            f"{r['stock_sample_us']:.0f} → {r['ranked_sample_us']:.0f} | {ratio_cell(r, 'sample_ratio')} | "
            f"{ratio_cell(r, 'step_ratio')} | {r['memory_ratio']:.4f}x | {r['rerank_ms']:.1f} ms | "
            f"{r['max_misplaced_share']:.2%} |"
        )
        controls.append(
            f"{size} {ratio_cell(r, 'ranking_sample_ratio')} / {ratio_cell(r, 'ranking_add_ratio')} | "
            f"{ratio_cell(r, 'twin_add_ratio')} / {ratio_cell(r, 'twin_add_alone_ratio')} / "
            f"{ratio_cell(r, 'twin_sample_ratio')} | {ratio_cell(r, 'busy_add_ratio')} / {ratio_cell(r, 'busy_sample_ratio')} |"
        )
    lines += controls
    checks = [
        ("sample ≤ 1.15x", "sample_ratio", 1.15),
        ("add between samples ≤ 1.05x", "add_ratio", 1.05),
        ("add, adds alone ≤ 1.05x", "add_alone_ratio", 1.05),
        ("memory ≤ 1.05x", "memory_ratio", 1.05),
        ("the ranking alone, sample ≤ 1.15x", "ranking_sample_ratio", 1.15),
        ("the ranking alone, add between samples ≤ 1.05x", "ranking_add_ratio", 1.05),
    ]
    steps = [r["step_ratio"] for r in data["results"]]
    answers.append(
        (
            "What does the ranked buffer cost per add + sample against SB3's?",
            f"{min(steps):.2f}–{max(steps):.2f}× over {len(steps)} sizes (medians)",
            "Replay buffer",
        )
    )
    verdicts = []
    for label, key, target in checks:
        met = sum(r[key] <= target for r in data["results"])
        every = sum(r.get(f"{key}_range", [r[key]] * 2)[1] <= target for r in data["results"])
        verdicts.append(f"{label}: {met} of {len(data['results'])} sizes by the median, {every} in every repeat")
    lines += [
        "",
        "Targets as measured: " + "; ".join(verdicts) + ".",
        "",
        "Ratios are ranked / stock per call; the columns and the controls: [the replay buffer tables](reading.md#the-replay-buffer-tables).",
        "",
        "![buffer throughput](img/buffer_throughput.png)",
        "",
    ]
    for path in sorted(RESULTS.glob("buffer_throughput_against_*.json")):  # a change to the buffer, before/after
        other = json.loads(path.read_text())
        lines += [
            f"Against commit `{other['against']}`: `python -m benchmarks.measure buffer_throughput --against {other['against']} "
            f"--repeats {other['repeats']} --steps {other['steps']}` (commit `{other['commit']}`): this commit's ranked "
            "buffer / that commit's, "
            "interleaved with the others in one run; the twin control reads what identical code does.",
            "",
            *table_head("| size | n_envs | sample | add + sample | twin: sample | twin: add + sample |"),
            *(
                f"| {r['size']:.0e} | {int(r['n_envs'])} | {ratio_cell(r, 'reference_sample_ratio')} | "
                f"{ratio_cell(r, 'reference_step_ratio')} | {ratio_cell(r, 'twin_sample_ratio')} | {ratio_cell(r, 'twin_step_ratio')} |"
                for r in other["results"]
            ),
            "",
        ]
    return lines


if __name__ == "__main__":
    main()
