"""Where a DDPG training step's time goes, per network size: python benchmarks/step_cost.py

For each configuration (``WIDTHxWIDTH/batch[/train_freq[/threads]]``: env steps per gradient step, default 1, and
torch threads, default 1) it times, per env step of ``model.learn`` after ``learning_starts``:
the whole step, and apart from it the action choice + env step (``predict`` and ``VecEnv.step``), the buffer
(``add`` + ``sample(batch)``, divided by ``train_freq``) and the gradient step (``model.train(1)``, less its sample,
divided by ``train_freq``). "Other" is the whole
minus these: SB3's bookkeeping and callbacks. The *floor* is the step with free networks: env + buffer + other.
Configurations run in blocks in a random order per repeat and the medians over ``--repeats``
are reported (the machine is noisy). Results: ``results/<name>.json`` and ``.png`` (``--name``, default step_cost).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import time
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch

from sb3_hybrid_ddpg.config import load_hyperparams
from sb3_hybrid_ddpg.factory import build_model, make_env

from common import RESULTS, save

CONFIGS = ["256x256/256", "128x128/256", "64x64/256", "64x64/128", "64x64/64", "64x64/256/2", "64x64/256/1/2"]


def parse(config: str) -> tuple[list[int], int, int, int]:
    """Hidden layers, batch size, train_freq and torch threads of ``WIDTHxWIDTH/batch[/train_freq[/threads]]``."""
    arch, batch, train_freq, threads = [*config.split("/"), "1", "1"][:4]
    return [int(w) for w in arch.split("x")], int(batch), int(train_freq), int(threads)


def build(config: str, warm_steps: int) -> tuple[Any, Any]:
    arch, batch, train_freq, _ = parse(config)
    hp = {**load_hyperparams("ddpg"), "batch_size": batch, "learning_starts": warm_steps, "train_freq": train_freq}
    hp["policy_kwargs"] = {"net_arch": arch}
    env = make_env("KukaReach-v0", "ranked", seed=0, env_kwargs=hp["env_kwargs"])
    model = build_model("ddpg", env, "ranked", hp, seed=0)
    model.learn(warm_steps + 50)  # fill past learning_starts, compile the code paths
    return model, env


def per_step(function: Any, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        function()
    return (time.perf_counter() - start) / n


def measure(model: Any, env: Any, steps: int, threads: int) -> dict[str, float]:
    torch.set_num_threads(threads)
    buffer, batch, every = model.replay_buffer, model.batch_size, model.train_freq.frequency
    obs = env.reset()

    def act() -> None:
        nonlocal obs
        action, _ = model.predict(obs, deterministic=False)
        obs, *_ = env.step(action)

    sample_s = per_step(lambda: buffer.sample(batch, env=model._vec_normalize_env), steps)
    row = np.zeros((1, *buffer.obs_shape), dtype=np.float32)
    action = np.zeros((1, buffer.action_dim), dtype=np.float32)
    add_s = per_step(lambda: buffer.add(row, row, action, np.zeros(1), np.zeros(1), [{}]), steps)
    train_s = per_step(lambda: model.train(gradient_steps=1, batch_size=batch), steps)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)  # one call: learn()'s own set-up is not a step's cost
    whole_s = (time.perf_counter() - start) / steps
    env_s = per_step(act, steps)
    gradient_s, sample_s = (train_s - sample_s) / every, sample_s / every  # per env step
    return {
        "whole_ms": 1e3 * whole_s,
        "env_ms": 1e3 * env_s,
        "buffer_ms": 1e3 * (add_s + sample_s),
        "gradient_ms": 1e3 * gradient_s,
        "other_ms": 1e3 * (whole_s - env_s - add_s - sample_s - gradient_s),
        "floor_ms": 1e3 * (whole_s - gradient_s),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=CONFIGS, help="WIDTHxWIDTH/batch")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per part and block")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--name", default="step_cost", help="results/<name>.json and .png")
    args = parser.parse_args()
    torch.set_num_threads(1)
    built = {config: build(config, 1000) for config in args.configs}
    rows: dict[str, list[dict[str, float]]] = {config: [] for config in args.configs}
    rng = random.Random(0)
    for repeat in range(args.repeats):
        for config in rng.sample(args.configs, len(args.configs)):
            rows[config].append(measure(*built[config], args.steps, parse(config)[3]))
            print(f"repeat {repeat} {config}: " + ", ".join(f"{k} {v:.2f}" for k, v in rows[config][-1].items()))
    keys = list(next(iter(rows.values()))[0])
    medians = {c: {k: float(np.median([r[k] for r in rs])) for k in keys} for c, rs in rows.items()}
    figure, axis = plt.subplots(figsize=(7, 3.5))
    bottom = np.zeros(len(medians))
    for key, colour in zip(["env_ms", "buffer_ms", "gradient_ms", "other_ms"], ["C0", "C1", "C3", "C7"], strict=True):
        values = np.array([medians[c][key] for c in medians])
        axis.bar(list(medians), values, bottom=bottom, label=key.removesuffix("_ms"), color=colour)
        bottom += values
    axis.set_ylabel("ms per env step (median)")
    axis.set_xlabel("hidden layers / batch size [/ train_freq [/ torch threads]]")
    axis.legend()
    data = {"steps": args.steps, "repeats": args.repeats, "runs": rows, "medians": medians}
    # The machine is shared: the 1-minute load average at the end says how busy it was (2 = both cores taken).
    path = save(args.name, {**data, "load_average": os.getloadavg()[0]}, figure)
    for config, median in medians.items():
        print(f"{config}: " + ", ".join(f"{k} {v:.2f}" for k, v in median.items()))
    print(f"wrote {path}")


def step_cost_section(name: str = "step_cost") -> list[str]:
    path = RESULTS / f"{name}.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    rows = [
        f"| {config} | {m['whole_ms']:.2f} | {m['env_ms']:.2f} | {m['buffer_ms']:.2f} | {m['gradient_ms']:.2f} | "
        f"{m['other_ms']:.2f} | {m['floor_ms']:.2f} |"
        for config, m in data["medians"].items()
    ]
    configs = " ".join(data["medians"])
    return [
        f"## Where a training step's time goes ({name})",
        "",
        f"`python benchmarks/step_cost.py --name {name} --configs {configs} --steps {data['steps']} --repeats "
        f"{data['repeats']}` (commit `{data['commit']}`, {data['machine']['cpus']} CPUs, torch "
        f"{data['versions']['torch']}): DDPG with the ranked buffer on `KukaReach-v0`, ms per env step, medians over "
        "the repeats; configurations interleaved in a random order per repeat. Configuration: hidden layers / batch "
        "[/ env steps per gradient step (`train_freq`) [/ torch threads]], 1 and 1 where not given. *Floor*: the step "
        "with free networks (everything but the gradient step). "
        f"1-minute load average at the end: {data.get('load_average', float('nan')):.1f} on 2 cores (other training "
        "ran beside it: compare rows, not absolute milliseconds).",
        "",
        "| configuration | whole step | predict + env step | buffer add + sample | gradient step | other | floor |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"![step cost](img/{name}.png)",
        "",
    ]


if __name__ == "__main__":
    main()
