"""What the critic learns under each reward: Q against Monte-Carlo returns, and the action signal in Q.

    python benchmarks/critic_probe.py                      # default rewards, seeds 0-2, 15k steps
    python benchmarks/critic_probe.py --methods original hybrid:use_direction=false,use_zone=false --seeds 0 1 2
    python benchmarks/critic_probe.py --task FetchReach-v4 --methods ddpg_her_safe ddpg_her_hybrid_tuned_safe \
        --timesteps 20000 --name critic_probe_fetch       # a cross_task.py task and its methods (HER among them)

Each run trains DDPG (the shipped KukaReach-v0 entry, the method's reward and buffer as in ``ablation.py``), then
runs ``--episodes`` deterministic test episodes on the *training* reward (up to 1,000 steps, whatever the env's own
limit) and, at every step t
that is at least ``1 / (1 - gamma)`` x 5 steps before a truncation (or in an episode that terminated):

- ``q``: the critic's Q(s_t, pi(s_t)); ``mc``: the discounted return of the rest of the episode;
- ``q_error`` = q - mc (bias) and the Pearson correlation of q and mc over all such steps;
- ``action_gap``: Q(s, pi(s)) - Q(s, pi(s) + noise), noise ~ N(0, noise_std) as in training, averaged over
  ``--perturbations`` draws: how much better the greedy action looks than the explored ones;
- ``q_spread``: the std of Q(s, pi(s)) over the steps, the scale that gap must stand out from;
- ``saturation``: per action dimension, the share of steps whose greedy action sits at the bound (|a| >= 0.99 in
  [-1, 1]): an actor driven into tanh's flat ends, where its gradient vanishes and it stops following the goal (a
  dimension the env ignores, FetchReach's gripper, may sit there harmlessly).

Results: ``results/<name>.json`` and ``.png`` (one point per run: action gap / Q spread against test success).
"""

from __future__ import annotations

import argparse
import importlib
import json
import tempfile
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from jobs import KUKA
from jobs import job as study_job
from tasks import TASKS

from common import RESULTS, save

#: A scaled action component this close to the bound of [-1, 1] counts as saturated.
SATURATED = 0.99


def setup(method: str, seed: int, task: str | None) -> dict[str, Any]:
    """A method's run as the ablation trains it on KukaReach-v0, or as the cross-task study does on ``task``."""
    return {"her": False, "gym_packages": [], **study_job(task or KUKA, method, seed)}


def probe(method: str, seed: int, timesteps: int, episodes: int, perturbations: int, task: str | None = None) -> dict:
    from sb3_hybrid_ddpg.config import ALGOS, shaping_kwargs
    from sb3_hybrid_ddpg.factory import make_env
    from sb3_hybrid_ddpg.runs import train_run

    job = setup(method, seed, task)
    for package in job["gym_packages"]:
        importlib.import_module(package)
    algo, variant, env_id, hp, reward_kwargs = (
        job[k] for k in ("algo", "variant", "env_id", "hyperparams", "reward_kwargs")
    )
    entry = {k: v for k, v in hp.items() if k != "n_envs"} | {"env_kwargs": job["env_kwargs"]}
    if reward_kwargs:
        entry["env_wrapper"] = [{"sb3_hybrid_ddpg.wrappers.HybridRewardWrapper": reward_kwargs}]
    # 1,000-step test episodes (KukaReach-v0's registered limit): long enough to compare Q with the return where an
    # env's own limit is shorter than the 5 / (1 - gamma) steps a comparison needs (FetchReach-v4: 50).
    test_kwargs = {**job["env_kwargs"], "max_episode_steps": 1000}
    shaping = shaping_kwargs(algo, entry)  # as the run trains: its discount the algorithm's
    test = make_env(env_id, variant, seed=10_000 + seed, env_kwargs=test_kwargs, reward_kwargs=shaping)
    with tempfile.TemporaryDirectory() as folder:  # trained by the package's run path, then read back
        run = Path(folder) / "run"
        train_run(run, algo, env_id, variant, timesteps, seed, her=job["her"], entry=entry, eval_episodes=0, verbose=0)
        # DDPG / TD3: its critic is read below; a HER model loads with an env.
        model: Any = ALGOS[algo].load(run / "model.zip", env=test, device="cpu")
    gamma, noise_std = float(hp["gamma"]), float(hp.get("noise_std", 0.1))
    horizon = int(5 / (1 - gamma))
    q_all, mc_all, gaps, successes, saturated = [], [], [], [], []
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        obs, rewards, qs, done, info = test.reset(), [], [], False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            with torch.no_grad():
                obs_t, _ = model.policy.obs_to_tensor(obs)
                act_t = torch.as_tensor(model.policy.scale_action(action), dtype=torch.float32)
                q = model.critic(obs_t, act_t)[0].item()
                noisy = np.clip(
                    model.policy.scale_action(action)
                    + rng.normal(0, noise_std, (perturbations, *model.action_space.shape)),
                    -1,
                    1,
                )
                repeated = (
                    {k: v.repeat(perturbations, 1) for k, v in obs_t.items()}
                    if isinstance(obs_t, dict)
                    else obs_t.repeat(perturbations, 1)
                )
                q_noisy = model.critic(repeated, torch.as_tensor(noisy, dtype=torch.float32))[0]
            gaps.append(q - q_noisy.mean().item())
            saturated.append(np.abs(model.policy.scale_action(action)).reshape(-1) >= SATURATED)
            qs.append(q)
            obs, reward, dones, infos = test.step(action)
            rewards.append(float(reward[0]))
            done, info = bool(dones[0]), infos[0]
        terminated = not info.get("TimeLimit.truncated", False)
        successes.append(float(info.get("is_success", 0.0)))
        returns = np.zeros(len(rewards))
        running = 0.0
        for t in reversed(range(len(rewards))):
            running = rewards[t] + gamma * running
            returns[t] = running
        usable = len(rewards) if terminated else max(0, len(rewards) - horizon)
        q_all += qs[:usable]
        mc_all += list(returns[:usable])
    test.close()
    q_arr, mc_arr = np.array(q_all), np.array(mc_all)
    return {
        "task": task or "KukaReach-v0",
        "method": method,
        "seed": seed,
        "timesteps": timesteps,
        "success_rate": float(np.mean(successes)),
        "steps_compared": len(q_arr),
        "q_mean": float(q_arr.mean()),
        "mc_mean": float(mc_arr.mean()),
        "q_error_mean": float((q_arr - mc_arr).mean()),
        "q_error_abs": float(np.abs(q_arr - mc_arr).mean()),
        "q_mc_correlation": float(np.corrcoef(q_arr, mc_arr)[0, 1]) if len(q_arr) > 2 else float("nan"),
        "action_gap": float(np.mean(gaps)),
        "q_spread": float(q_arr.std()),
        "gap_over_spread": float(np.mean(gaps) / q_arr.std()),
        "saturation": np.mean(saturated, axis=0).tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--methods",
        nargs="+",
        default=[
            "original",
            "hybrid:use_sparse=false,use_direction=false,use_zone=false",
            "hybrid:use_direction=false,use_zone=false",
            "hybrid_potential",
        ],
    )
    parser.add_argument("--task", choices=sorted(TASKS), help="a cross_task.py task (default: the Kuka ablation's)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--timesteps", type=int, default=15000)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--perturbations", type=int, default=16)
    parser.add_argument("--name", default="critic_probe", help="results/<name>.json and .png")
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = RESULTS / f"{args.name}.json"
    done = json.loads(path.read_text())["runs"] if path.exists() else []
    runs = [r for r in done if r["method"] in args.methods and r["seed"] in args.seeds]
    figure, axis = plt.subplots(figsize=(6, 4))
    for seed in args.seeds:
        for method in args.methods:
            if any(r["method"] == method and r["seed"] == seed for r in runs):
                continue  # resumable: a finished run is kept
            runs.append(probe(method, seed, args.timesteps, args.episodes, args.perturbations, args.task))
            print(json.dumps(runs[-1]), flush=True)
            save(args.name, {"runs": runs, "args": vars(args)}, figure)
    for index, method in enumerate(args.methods):
        mine = [r for r in runs if r["method"] == method]
        axis.scatter([r["gap_over_spread"] for r in mine], [r["success_rate"] for r in mine], color=f"C{index}",
                     label=method[:60])  # fmt: skip
    axis.set_xlabel("action gap / Q spread")
    axis.set_ylabel("test success")
    axis.legend(fontsize=6)
    print(f"wrote {save(args.name, {'runs': runs, 'args': vars(args)}, figure)}")


def critic_probe_section(name: str = "critic_probe") -> list[str]:
    """Issue 13's mechanism: the critic's Q against Monte-Carlo returns, and the greedy action's margin in Q."""
    path = RESULTS / f"{name}.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    keys = ["success_rate", "q_mean", "mc_mean", "q_error_abs", "q_mc_correlation", "action_gap", "q_spread"]
    rows = []
    args = data["args"]
    # A probe of chosen seeds (a cross-task one: a failed seed against a succeeding one) shows each run; else medians.
    groups = (
        [[r] for r in sorted(data["runs"], key=lambda r: (r["method"], r["seed"]))]
        if args.get("task")
        else [[r for r in data["runs"] if r["method"] == m] for m in dict.fromkeys(r["method"] for r in data["runs"])]
    )
    for mine in groups:
        medians = [float(np.median([r[k] for r in mine])) for k in keys]
        ratio = float(np.median([r["gap_over_spread"] for r in mine]))
        # Older probes did not measure saturation.
        by_dim: list[float] = (
            np.median([r["saturation"] for r in mine], axis=0).tolist() if "saturation" in mine[0] else []
        )
        saturation = " / ".join(f"{share:.0%}" for share in by_dim) or "—"
        rows.append(
            f"| `{mine[0]['method']}` | {sorted(r['seed'] for r in mine)} | {medians[0]:.0%} | {medians[1]:.2f} | "
            f"{medians[2]:.2f} | {medians[3]:.2f} | {medians[4]:.2f} | {medians[5]:.4f} | {medians[6]:.3f} | {ratio:.3f} | {saturation} |"
        )
    return [
        f"## What the critic learns under each reward ({name})",
        "",
        f"`python benchmarks/critic_probe.py{' --task ' + args['task'] if args.get('task') else ''} --methods "
        f"{' '.join(args['methods'])} --seeds {' '.join(map(str, args['seeds']))} --timesteps {args['timesteps']} "
        f"--episodes {args['episodes']} --name {name}` (commit `{data['commit']}`): "
        + (
            f"the `{args['task']}` methods of `benchmarks/cross_task.py`, as that study trains them"
            if args.get("task")
            else "DDPG with the shipped `KukaReach-v0` entry and the method's reward"
        )
        + ", then deterministic test episodes (up to 1,000 steps) on the training reward. "
        "Q: the critic's Q(s, π(s)); MC: the discounted return actually collected from s (steps within 5/(1 − γ) of a "
        "truncation left out); action gap: Q(s, π(s)) minus the mean Q of 16 exploration-noise perturbations of π(s); "
        "Q spread: the std of Q over the visited states; saturated: per action dimension, the share of steps whose greedy "
        "action sits at the bound of [-1, 1] (|a| ≥ 0.99; — where a probe did not measure it). Medians over seeds.",
        "",
        "| method | seeds | test success | Q mean | MC mean | mean abs(Q − MC) | corr(Q, MC) | action gap | Q spread | gap / spread | saturated |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"![critic probe](img/{name}.png)",
        "",
    ]


if __name__ == "__main__":
    main()
