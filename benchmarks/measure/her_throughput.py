"""EpisodeRankedHerReplayBuffer and PrioritizedHerReplayBuffer vs SB3's HerReplayBuffer: the cost of one add + one
sample(256) (and, for the prioritized one, the batch's priority update), interleaved.

    python -m benchmarks.measure her_throughput [--size 1000000] [--blocks 20] [--block 500] [--repeats 3]

The buffers start full (and wrapped) with ``--size`` transitions of 50-step episodes of a pushing-sized goal
env (observation 18, goals 3, action 4, panda-gym's PandaPush-v3), with random episode scores and random priorities,
then run the training schedule: one ``add`` and one ``sample(256)`` per env step (HER's ``future`` strategy, 4 goals,
the reward recomputed by the env for the relabelled 80 %) and, for PER, one ``update_priorities`` of the batch with
new |TD errors| (issue #40's bar: <= 1.5x SB3's add + sample), an episode ending every 50 steps, so the ranked
buffer re-ranks every 50 steps as in training. Blocks of ``--block`` steps run the buffers in a random order per
block, so machine noise hits all alike; times are this process's CPU time (``time.process_time``, as
``per_throughput``); the cost per step is the median over blocks, a ratio the median over repeats (with their range).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
from gymnasium import spaces
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_hybrid_ddpg import EpisodeRankedHerReplayBuffer
from sb3_hybrid_ddpg.prioritized import PrioritizedHerReplayBuffer

from common import RESULTS, Summary, save

EPISODE = 50
BUFFERS = {"stock": HerReplayBuffer, "ranked": EpisodeRankedHerReplayBuffer, "per": PrioritizedHerReplayBuffer}


class PushSized(gym.Env):
    """Only the spaces and a vectorised sparse ``compute_reward``: what a buffer touches."""

    def __init__(self) -> None:
        goal = spaces.Box(-10, 10, (3,), np.float32)
        observation = spaces.Box(-10, 10, (18,), np.float32)
        self.observation_space = spaces.Dict({"observation": observation, "achieved_goal": goal, "desired_goal": goal})
        self.action_space = spaces.Box(-1, 1, (4,), np.float32)

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
        return -(np.linalg.norm(achieved - desired, axis=-1) > 0.05).astype(np.float32)


def filled(cls: type[HerReplayBuffer], size: int, env: DummyVecEnv) -> HerReplayBuffer:
    buffer = cls(size, env.observation_space, env.action_space, env, device="cpu")  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    for store in (buffer.observations, buffer.next_observations):
        for array in store.values():
            array[:] = rng.standard_normal(array.shape, dtype=np.float32)
    buffer.rewards[:] = -(rng.random(buffer.rewards.shape) < 0.9).astype(np.float32)
    rows = np.arange(size)
    buffer.ep_start[:, 0] = rows - rows % EPISODE
    buffer.ep_length[:, 0] = EPISODE
    if isinstance(buffer, EpisodeRankedHerReplayBuffer):
        buffer.episode_scores[:, 0] = buffer.rewards[:, 0].reshape(-1, EPISODE).sum(1).repeat(EPISODE)
        buffer.read_episodes()  # its episode table, from the arrays written here
    buffer.full, buffer.pos = True, 0
    if isinstance(buffer, PrioritizedHerReplayBuffer):
        buffer.update_priorities(np.arange(size), rng.exponential(1.0, size))
    return buffer


def run_block(buffer: HerReplayBuffer, steps: int, step0: int, rng: np.random.Generator) -> float:
    obs = {k: np.zeros((1, *v.shape[2:]), np.float32) for k, v in buffer.observations.items()}
    td_errors = rng.exponential(1.0, (steps, 256))
    start = time.process_time()
    for i, step in enumerate(range(step0, step0 + steps)):
        done = np.array([(step + 1) % EPISODE == 0])
        buffer.add(obs, obs, np.zeros((1, 4)), np.array([-1.0]), done, [{"is_success": False}])
        batch: Any = buffer.sample(256)
        if isinstance(buffer, PrioritizedHerReplayBuffer):
            buffer.update_priorities(batch.indices, td_errors[i])
    return (time.process_time() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=1_000_000)
    parser.add_argument("--blocks", type=int, default=20)
    parser.add_argument("--block", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    env = DummyVecEnv([PushSized])
    rng = np.random.default_rng(0)
    ratios: dict[str, list[float]] = {"ranked": [], "per": []}
    per_step: dict[str, list[float]] = {name: [] for name in BUFFERS}
    for _ in range(args.repeats):
        buffers = {name: filled(cls, args.size, env) for name, cls in BUFFERS.items()}
        times: dict[str, list[float]] = {name: [] for name in buffers}
        for block in range(args.blocks):
            for name in rng.permutation(list(buffers)):
                times[name].append(run_block(buffers[name], args.block, block * args.block, rng))
        medians = {name: float(np.median(t)) for name, t in times.items()}
        for name, value in medians.items():
            per_step[name].append(value)
        for name in ratios:
            ratios[name].append(medians[name] / medians["stock"])
        shown = ", ".join(f"{name} {value * 1e3:.3f} ms" for name, value in medians.items())
        print(f"{shown} per step: ranked {ratios['ranked'][-1]:.2f}x, PER {ratios['per'][-1]:.2f}x", flush=True)
    result = {
        "size": args.size,
        "blocks": args.blocks,
        "block": args.block,
        "repeats": args.repeats,
        "ms_per_step": {name: [v * 1e3 for v in values] for name, values in per_step.items()},
        "ratio_median": float(np.median(ratios["ranked"])),
        "ratio_range": [float(min(ratios["ranked"])), float(max(ratios["ranked"]))],
        "per_ratio_median": float(np.median(ratios["per"])),
        "per_ratio_range": [float(min(ratios["per"])), float(max(ratios["per"]))],
    }
    figure, axis = plt.subplots(figsize=(5, 3))
    axis.boxplot(
        [result["ms_per_step"][name] for name in BUFFERS],
        tick_labels=["HerReplayBuffer", "EpisodeRanked", "Prioritized"],
    )
    axis.set_ylabel("ms per step (PER: + priority update)")
    axis.set_title(
        f"{args.size:,} stored: ranked {result['ratio_median']:.2f}x, PER {result['per_ratio_median']:.2f}x SB3's"
    )
    print(
        f"ranked / stock: median {result['ratio_median']:.2f}x, PER / stock {result['per_ratio_median']:.2f}x over "
        f"{args.repeats} repeats; wrote {save('her_throughput', result, figure)}"
    )


def her_throughput_section(answers: Summary) -> list[str]:
    """The episode-ranked (issue #43's goal: <= 0.5x) and the prioritized (issue #40's bar: <= 1.5x) HER buffers'
    cost per step against SB3's HerReplayBuffer's add + sample at 1e6."""
    path = RESULTS / "her_throughput.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    stock, ranked = (np.median(data["ms_per_step"][name]) for name in ("stock", "ranked"))
    low, high = data["ratio_range"]
    answers.append(
        (
            f"Does the episode-ranked HER buffer's add + sample cost ≤ 0.5× SB3's HerReplayBuffer at {data['size']:,} stored?",
            f"{'yes' if data['ratio_median'] <= 0.5 else 'no'}: {data['ratio_median']:.2f}× ({low:.2f}–{high:.2f})",
            "The episode-ranked HER buffer's cost (her_throughput)",
        )
    )
    per = ""
    if "per_ratio_median" in data:  # measured with the prioritized HER buffer beside
        ratio, (per_low, per_high) = data["per_ratio_median"], data["per_ratio_range"]
        per = (
            f" PrioritizedHerReplayBuffer's add, sample and priority update of the batch {np.median(data['ms_per_step']['per']):.2f} ms, "
            f"{ratio:.2f}× SB3's add + sample (range {per_low:.2f}–{per_high:.2f}): SB3's HER buffer finds the "
            "transitions it may sample by scanning every stored one at each batch, the prioritized one draws from its "
            "tree, where a transition of an unfinished episode has priority 0."
        )
        answers.append(
            (
                f"Does prioritized HER's add + sample + priority update cost ≤ 1.5× SB3's HerReplayBuffer's add + sample at {data['size']:,} stored?",
                f"{'yes' if ratio <= 1.5 else 'no'}: {ratio:.2f}× ({per_low:.2f}–{per_high:.2f})",
                "The episode-ranked HER buffer's cost (her_throughput)",
            )
        )
    return [
        "## The episode-ranked HER buffer's cost (her_throughput)",
        "",
        f"`python -m benchmarks.measure her_throughput --size {data['size']} --blocks {data['blocks']} --block {data['block']} "
        f"--repeats {data['repeats']}` (commit `{data['commit']}`{' with uncommitted edits' * data['dirty']}): one "
        "`add` and one `sample(256)` per step of "
        f"{EPISODE}-step episodes, {data['size']:,} stored, the buffers interleaved in a random order per block; "
        f"SB3's HerReplayBuffer {stock:.2f} ms, EpisodeRankedHerReplayBuffer {ranked:.2f} ms per step (medians), "
        f"ratio {data['ratio_median']:.2f}× (median over the repeats, range {low:.2f}–{high:.2f}).{per}",
        "",
        "![HER buffer throughput](img/her_throughput.png)",
        "",
    ]


if __name__ == "__main__":
    main()
