"""Which starts a trained goal policy solves: test success by the distance its episode starts from the goal.

    python benchmarks/distance_probe.py --task PandaPush-v3 --methods ddpg_her ddpg_her_ranked --episodes 200

Issue #23's question on pushing: episode-ranked HER replays most the episodes of highest return, there the quickest
successes; which starts does it learn to solve, against stock HER? Every finished ``cross_task.py`` run of the methods
that kept its model (``results/cross_task/runs/<task>/<run>/model.zip``) plays ``--episodes`` deterministic test
episodes on the task's native env from ``reset(seed=10_000 + i)``: the run's own final test starts first (its
success over them is stored beside the record's; they can differ by a few episodes: SB3 takes one more gradient step
after the last collected step, the one the record's final test followed, and the tests query the policy for several
episodes at once, whose rounding changes some pushing outcomes against one query per episode here), and
the same starts for every model. Each episode's start distance is ``|achieved_goal - desired_goal|`` after the reset
(on pushing: the object's); the starts are cut into ``--bins`` bins of equal count. Results: ``results/<name>.json``
and ``.png``.
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import json
from typing import Any

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch
from jobs import job as task_job
from records import load
from tasks import TASKS, file_stem

from common import RESULTS, save

FOLDER = RESULTS / "cross_task"


def play(method: str, seed: int, task: str, episodes: int) -> dict[str, Any] | None:
    """One finished run's model on ``episodes`` test starts: each start's distance and whether it succeeded."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_hybrid_ddpg.config import ALGOS

    job = task_job(task, method, seed)
    path = FOLDER / f"{job['name']}.json"
    model_path = FOLDER / "runs" / job["name"] / "model.zip"
    record = load(path) if path.is_file() else {}
    if not (record.get("finished") and model_path.is_file()):
        return None
    for package in job["gym_packages"]:
        importlib.import_module(package)
    env = gym.make(job["env_id"], **job["test_env_kwargs"])
    # The buffer is not played from: a small one (the HER buffer needs the env to be built).
    model = ALGOS[job["algo"]].load(model_path, env=DummyVecEnv([lambda: env]), buffer_size=1000, device="cpu")
    starts, successes = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=10_000 + i)
        starts.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(float(info["is_success"]))
    env.close()
    final = successes[: record["config"]["checkpoint_episodes"]]
    return {"method": method, "seed": seed, "start_distance": starts, "success": successes,
            "record_final": record["curve"][-1]["success_rate"], "probe_final": float(np.mean(final))}  # fmt: skip


def by_bin(runs: list[dict[str, Any]], bins: int) -> tuple[list[float], dict[str, list[list[float]]]]:
    """The bin edges (equal counts over the starts) and, per method, each seed's success rate per bin."""
    starts = np.asarray(runs[0]["start_distance"])
    edges = np.quantile(starts, np.linspace(0, 1, bins + 1))
    index = np.clip(np.searchsorted(edges, starts, side="right") - 1, 0, bins - 1)
    rates: dict[str, list[list[float]]] = {}
    for run in runs:
        success = np.asarray(run["success"])
        rates.setdefault(run["method"], []).append([float(success[index == b].mean()) for b in range(bins)])
    return [float(e) for e in edges], rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS), default="PandaPush-v3")
    parser.add_argument("--methods", nargs="+", default=["ddpg_her", "ddpg_her_ranked"])
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(10, 20)))
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--bins", type=int, default=4)
    parser.add_argument("--name", default="distance_probe", help="results/<name>.json and .png")
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = RESULTS / f"{args.name}.json"
    before = json.loads(path.read_text()) if path.is_file() else {"args": {}, "runs": []}
    same = all(before["args"].get(k) == getattr(args, k) for k in ("task", "episodes"))
    done = {(r["method"], r["seed"]): r for r in before["runs"] if same}  # resumable: a played run is kept
    runs = [
        r for m in args.methods for s in args.seeds if (r := done.get((m, s)) or play(m, s, args.task, args.episodes))
    ]
    if not runs:
        raise SystemExit(f"no finished run of {args.methods} on {args.task} kept its model under {FOLDER / 'runs'}")
    for run in runs:
        print(f"{file_stem(run['method'])} seed {run['seed']}: final {run['probe_final']:.2f} "
              f"(record {run['record_final']:.2f})", flush=True)  # fmt: skip
    edges, rates = by_bin(runs, args.bins)
    figure, axis = plt.subplots(figsize=(6, 4))
    centres = [(a + b) / 2 for a, b in itertools.pairwise(edges)]
    for index, (method, seeds) in enumerate(rates.items()):
        low, median, high = np.percentile(seeds, [25, 50, 75], axis=0)
        axis.errorbar(centres, median, yerr=[median - low, high - median], color=f"C{index}", capsize=3,
                      label=f"{method} ({len(seeds)} seeds)", marker="o")  # fmt: skip
    axis.set_xlabel("start distance from the goal, m (bin centres; equal-count bins)")
    axis.set_ylabel("test success (median, IQR over seeds)")
    axis.legend(fontsize=7)
    data = {"args": vars(args), "edges": edges, "rates": rates, "runs": runs}
    print(json.dumps({"edges": edges, "median_rates": {m: np.median(s, axis=0).tolist() for m, s in rates.items()}}))
    print(f"wrote {save(args.name, data, figure)}")


if __name__ == "__main__":
    main()
