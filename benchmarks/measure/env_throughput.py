"""Single-process env steps/s with random actions: KukaReach-v0 and the other arms (FrankaReach-v0, XArm6Reach-v0)
vs panda-gym PandaReach-v3, interleaved.

    python -m benchmarks.measure env_throughput [--steps 3000] [--repeats 7]

Each repeat times every env back to back (the order turns each repeat), so machine noise hits them alike;
the figure is the median over repeats of each arm's per-repeat ratio to PandaReach-v3. The raw ``stepSimulation`` rate of the
Kuka scene (physics only, per env step of ``n_substeps`` calls) is the physical limit.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import panda_gym  # noqa: F401

import sb3_hybrid_ddpg  # noqa: F401

from common import RESULTS, Summary, save, table_head

#: The envs timed: the Kuka, the other arms of issue #39 and panda-gym's reach (the bar: each arm >= 5x its rate).
ENVS = {"kuka": "KukaReach-v0", "franka": "FrankaReach-v0", "xarm6": "XArm6Reach-v0", "panda": "PandaReach-v3"}
ARMS = ("franka", "xarm6")


def steps_per_second(env: gym.Env, n_steps: int, seed: int) -> float:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(n_steps)]  # sampling is not part of the env's cost
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def physics_limit(env: gym.Env, n_steps: int) -> float:
    unwrapped: Any = env.unwrapped  # KukaReachEnv: its PyBullet client and substeps
    client = unwrapped._client
    start = time.perf_counter()
    for _ in range(n_steps * unwrapped.n_substeps):
        client.stepSimulation()
    return n_steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    envs = {name: gym.make(env_id) for name, env_id in ENVS.items()}
    rows = []
    for repeat in range(args.repeats):
        names = list(envs)
        order = names[repeat % len(names) :] + names[: repeat % len(names)]
        row = {name: steps_per_second(envs[name], args.steps, repeat) for name in order}
        row = {name: row[name] for name in names}
        row["kuka_physics_only"] = physics_limit(envs["kuka"], args.steps)
        row["ratio"] = row["kuka"] / row["panda"]
        for arm in ARMS:
            row[f"{arm}_ratio"] = row[arm] / row["panda"]
        rows.append(row)
        print(f"repeat {repeat}: " + ", ".join(f"{k} {v:.1f}" for k, v in row.items()), flush=True)
    for env in envs.values():
        env.close()
    median = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    print(
        f"median steps/s: KukaReach-v0 {median['kuka']:.0f}, PandaReach-v3 {median['panda']:.0f}, "
        f"ratio {median['ratio']:.2f}x (target >= 5x); Kuka physics only {median['kuka_physics_only']:.0f}; "
        + ", ".join(f"{ENVS[arm]} {median[f'{arm}_ratio']:.2f}x" for arm in ARMS)
    )
    figure, axis = plt.subplots(figsize=(6, 3.5))
    keys = ["kuka", *ARMS, "panda", "kuka_physics_only"]
    labels = [*(ENVS[k] for k in keys[:-1]), "Kuka stepSimulation only"]
    colors = ["tab:blue", *(["tab:cyan"] * len(ARMS)), "tab:gray", "tab:green"]
    axis.bar(labels, [median[k] for k in keys], color=colors)
    axis.tick_params(axis="x", labelsize=7)
    for x, key in enumerate(keys):
        axis.scatter([x] * len(rows), [r[key] for r in rows], color="black", s=8, zorder=3)
    axis.set_ylabel("env steps / s (single process)")
    axis.set_title(f"Env throughput, median of {args.repeats} interleaved repeats: ratio {median['ratio']:.1f}x")
    save("env_throughput", {"steps": args.steps, "repeats": rows, "median": median}, figure)


def env_section(answers: Summary) -> list[str]:
    path = RESULTS / "env_throughput.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    m = data["median"]
    answers.append(
        (
            "How fast does KukaReach-v0 step against panda-gym's PandaReach-v3?",
            f"{m['ratio']:.1f}× the steps per second",
            "Env throughput",
        )
    )
    return [
        "## Env throughput",
        "",
        "`python -m benchmarks.measure env_throughput` — single process, random actions, "
        f"{data['steps']} steps per env and repeat, {len(data['repeats'])} interleaved repeats (commit `{data['commit']}`, "
        f"{data['machine']['cpus']} CPUs, pybullet {data['versions']['pybullet']}, panda-gym {data['versions']['panda-gym']}).",
        "",
        *table_head("| env | median steps/s |"),
        f"| `KukaReach-v0` (2 × 1/60 s physics substeps per step) | {m['kuka']:.0f} |",
        f"| panda-gym `PandaReach-v3` (20 × 1/500 s substeps) | {m['panda']:.0f} |",
        f"| Kuka `stepSimulation` only (the physical limit) | {m['kuka_physics_only']:.0f} |",
        *(
            f"| `{env_id}` ({m[f'{arm}_ratio']:.1f}x PandaReach-v3) | {m[arm]:.0f} |"
            for arm, env_id in (("franka", "FrankaReach-v0"), ("xarm6", "XArm6Reach-v0"))
            if arm in m
        ),
        "",
        f"Median per-repeat ratio KukaReach-v0 / PandaReach-v3: **{m['ratio']:.1f}x** (target ≥ 5x). "
        "The commanded joint motion is simulated by PyBullet's position controller, not teleported.",
        "",
        "![env throughput](img/env_throughput.png)",
        "",
    ]


if __name__ == "__main__":
    main()
