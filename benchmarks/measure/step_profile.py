"""Where an env step of HER training goes (issue #43): env, acting, the buffer's add and sample, the gradient step and
the rest of the Python loop, per algorithm x backend (SB3, SBX) x buffer, on PandaPush-v3 with the studies' settings.

    python -m benchmarks.measure step_profile [--steps 1500] [--repeats 3] [--configs td3/sb3/her td3/sbx/ranked ...]

A config is ``ALGO/BACKEND/BUFFER[/TRAIN_FREQ]``: BUFFER ``her`` is SB3's ``HerReplayBuffer`` (the study's ``*_her``
methods), ``ranked`` the ``EpisodeRankedHerReplayBuffer``; TRAIN_FREQ n trains every n env steps with n gradient
steps (the same updates per env step, fewer calls; SBX jits the n steps into one call). The model is built as
``build_model`` builds the study's runs (the rl-zoo3 entry with PandaPush-v3's hyperparameters from tasks.py,
HER's defaults), on one env, one torch thread and one XLA thread. Each repeat fills every model to
``learning_starts`` (untimed; SBX compiles here too), then times ``--steps`` env steps of ``learn``; the methods of
that one model are wrapped with timers, so the parts add up to the measured step: env = ``env.step``, act =
``_sample_action``, add = ``replay_buffer.add``, sample = ``replay_buffer.sample``, gradient = ``train`` less its
sample, loop = the rest. Configs run in a rotated order per repeat; the figure is the median over repeats.

The floor: a gradient step's matrix products cannot take less than their floating-point operations over the rate at
which this core multiplies matrices. Each repeat times torch's 256 x 256 x 256 product (one thread) beside the
configs; a config's floor is its gradient step's multiply-adds (counted from its networks: the critics' update,
the target, the actor's update every ``policy_delay`` steps; forward and backward, 3x the forward's) over that rate.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import itertools

import matplotlib.pyplot as plt
import numpy as np
import torch
from tasks import TASKS

from sb3_hybrid_ddpg.config import load_hyperparams
from sb3_hybrid_ddpg.factory import build_model, make_env

from common import RESULTS, Summary, save, table_head

ENV_ID = "PandaPush-v3"
PARTS = ("env", "act", "add", "sample", "gradient", "loop")
DEFAULT_CONFIGS = [
    "td3/sb3/her", "td3/sb3/ranked", "td3/sbx/her", "td3/sbx/ranked", "ddpg/sb3/her", "ddpg/sb3/ranked",
    "td3/sbx/ranked/4", "td3/sbx/ranked/16",
]  # fmt: skip


def build(config: str) -> Any:
    algo, backend, buffer, *freq = config.split("/")
    import panda_gym  # noqa: F401  (registers PandaPush-v3)

    hyperparams = {**load_hyperparams(algo, ENV_ID), **TASKS[ENV_ID]["hyperparams"]}
    if freq:
        hyperparams.update(train_freq=int(freq[0]), gradient_steps=int(freq[0]))
    variant = {"her": "original", "ranked": "ranked"}[buffer]
    env = make_env(ENV_ID, variant, 1, 0, hyperparams.get("env_kwargs"))
    return build_model(algo, env, variant, hyperparams, seed=0, her=True, backend=backend)


def matmul_gflops(size: int = 256, calls: int = 400) -> float:
    """This core's rate for one float32 matrix product of ``size``, in GFLOP/s (one torch thread)."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    for _ in range(20):
        a @ b
    start = time.perf_counter()
    for _ in range(calls):
        a @ b
    return 2 * size**3 * calls / (time.perf_counter() - start) / 1e9


def gradient_flops(model: Any, net_arch: list[int]) -> float:
    """Floating-point operations of the matrix products in one of ``model``'s (DDPG's / TD3's) gradient steps."""
    from gymnasium.spaces import flatdim

    obs, act, batch = flatdim(model.observation_space), flatdim(model.action_space), model.batch_size

    def forward(inputs: int, outputs: int) -> float:
        widths = [inputs, *net_arch, outputs]
        return sum(2.0 * batch * i * o for i, o in itertools.pairwise(widths))

    actor, critic = forward(obs, act), forward(obs + act, 1)
    n_critics = 1 if model.__class__.__name__ == "DDPG" else 2
    update = n_critics * 3 * critic + (actor + n_critics * critic)  # the critics' loss, its target
    return update + (3 * actor + 3 * critic) / model.policy_delay  # the actor's loss through one critic


def timed(model: Any) -> dict[str, float]:
    """Wrap the model's env step, act, add, sample and train with timers; return the running totals (seconds)."""
    totals = dict.fromkeys(("env", "act", "add", "sample", "train"), 0.0)

    def wrap(owner: Any, name: str, part: str) -> None:
        inner: Callable[..., Any] = getattr(owner, name)

        def call(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                totals[part] += time.perf_counter() - start

        setattr(owner, name, call)

    wrap(model.env, "step", "env")
    wrap(model, "_sample_action", "act")
    wrap(model.replay_buffer, "add", "add")
    wrap(model.replay_buffer, "sample", "sample")
    wrap(model, "train", "train")
    return totals


def measure(model: Any, steps: int) -> dict[str, float]:
    """ms per env step of each part over ``steps`` env steps of ``learn``, after filling to ``learning_starts``."""
    if model.num_timesteps == 0:
        model.learn(model.learning_starts + 10, progress_bar=False)  # the fill, and SBX's compilation: untimed
        model._totals = timed(model)
    totals = model._totals
    before = dict(totals)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False, progress_bar=False)
    wall = time.perf_counter() - start
    spent = {k: totals[k] - before[k] for k in totals}
    parts = {
        "env": spent["env"],
        "act": spent["act"],
        "add": spent["add"],
        "sample": spent["sample"],
        "gradient": spent["train"] - spent["sample"],
    }
    parts["loop"] = wall - sum(parts.values())
    return {k: 1000 * v / steps for k, v in {**parts, "total": wall}.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1500, help="timed env steps per config and repeat")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks per config, in rotated order")
    parser.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS, help="ALGO/BACKEND/BUFFER[/TRAIN_FREQ]")
    parser.add_argument("--name", default="step_profile", help="results/<name>.json and .png")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    models = {config: build(config) for config in args.configs}
    runs: dict[str, list[dict[str, float]]] = {config: [] for config in args.configs}
    flops = {c: gradient_flops(m, TASKS[ENV_ID]["hyperparams"]["policy_kwargs"]["net_arch"]) for c, m in models.items()}
    load, gflops = [os.getloadavg()[0]], []
    for repeat in range(args.repeats):
        shift = repeat % len(args.configs)
        for config in args.configs[shift:] + args.configs[:shift]:
            runs[config].append(measure(models[config], args.steps))
            row = runs[config][-1]
            print(f"repeat {repeat} {config:20s} " + " ".join(f"{k} {v:6.2f}" for k, v in row.items()), flush=True)
            gflops.append(matmul_gflops())
        load.append(os.getloadavg()[0])
    rate = float(np.median(gflops))
    median = {c: {k: float(np.median([r[k] for r in rs])) for k in [*PARTS, "total"]} for c, rs in runs.items()}
    for config, row in median.items():
        row["gradient_floor"] = flops[config] / rate / 1e6  # ms: one gradient step per env step in every config
    baseline = median[args.configs[0]]["total"]
    print(f"\nms per env step, median of {args.repeats} repeats of {args.steps} steps; ratio to {args.configs[0]}")
    print(f"{'config':20s} " + " ".join(f"{p:>8s}" for p in [*PARTS, "total", "ratio", "floor"]))
    for config, row in median.items():
        cells = " ".join(f"{row[p]:8.2f}" for p in [*PARTS, "total"])
        print(f"{config:20s} {cells} {row['total'] / baseline:8.2f} {row['gradient_floor']:8.2f}")
    print(f"matrix products: {rate:.1f} GFLOP/s (median over {len(gflops)} timings)")
    figure, axis = plt.subplots(figsize=(8, 0.45 * len(median) + 1))
    left = np.zeros(len(median))
    for part in PARTS:
        values = np.array([median[c][part] for c in median])
        axis.barh(list(median), values, left=left, label=part)
        left += values
    axis.invert_yaxis()
    axis.set_xlabel(f"ms per env step on {ENV_ID} (median of {args.repeats} repeats)")
    axis.legend(ncol=len(PARTS), loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    data = {
        "command": " ".join(
            ["python -m benchmarks.measure step_profile", *(argv if argv is not None else sys.argv[1:])]
        ),
        "env_id": ENV_ID,
        "steps": args.steps,
        "repeats": args.repeats,
        "configs": args.configs,
        "median_ms": median,
        "runs_ms": runs,
        "load_average": load,
        "matmul_gflops": gflops,
        "gradient_mflop": {c: f / 1e6 for c, f in flops.items()},
        "xla_flags": os.environ.get("XLA_FLAGS"),
    }
    print(f"wrote {save(args.name, data, figure)}")


def step_profile_section(answers: Summary) -> list[str]:
    """Issue #43's profile: where a HER step goes on PandaPush-v3, per algorithm x backend x buffer, and its floor."""
    path = RESULTS / "step_profile.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    parts = ["env", "act", "add", "sample", "gradient", "loop", "total"]
    baseline, median = data["configs"][0], data["median_ms"]
    rows = [
        f"| `{config}` | " + " | ".join(f"{row[p]:.2f}" for p in parts)
        + f" | {1000 / row['total']:.0f} | {row['total'] / median[baseline]['total']:.2f} | {row['gradient_floor']:.2f} |"
        for config, row in median.items()
    ]  # fmt: skip
    best = min(median, key=lambda c: median[c]["total"])
    # The least a step can cost with these networks: the env and acting as measured, the gradient at its floor.
    floor = min((r["env"] + r["act"] + r["gradient_floor"]) / median[baseline]["total"] for r in median.values())
    answers.append(
        (
            f"How fast can TD3 + HER on {data['env_id']} get on one core (issue #43: ≤ 0.35× today)?",
            f"`{best}`: {median[best]['total'] / median[baseline]['total']:.2f}× `{baseline}`; the matrix products "
            f"alone bound it at ≥ {floor:.2f}×",
            "Where a HER step goes (step_profile)",
        )
    )
    return [
        "## Where a HER step goes (step_profile)",
        "",
        f"`{data['command']}` (commit `{data['commit']}`{' with uncommitted edits' * data['dirty']}, "
        f"{data['machine']['cpus']} CPUs, "
        f"1-minute load average {min(data['load_average']):.1f}–{max(data['load_average']):.1f}): ms per env step, "
        f"medians of {data['repeats']} repeats of {data['steps']} steps; *floor*: the gradient step's matrix products "
        f"at this core's measured {np.median(data['matmul_gflops']):.0f} GFLOP/s.",
        "",
        *table_head(
            "| config | env | act | add | sample | gradient | loop | total | env steps/s | / first | gradient floor |"
        ),
        *rows,
        "",
        "![step profile](img/step_profile.png)",
        "",
    ]


if __name__ == "__main__":
    main()
