"""What prioritized HER's priorities carry (issue #40's measured reason, where no replay beats uniform HER): the
final models of a study's finished runs, on transitions their own policies collect.

    python -m benchmarks.measure her_priorities [--study replay] [--task PandaPush-v3]
        [--methods ddpg_her_per ddpg_her ddpg_her_per:loss_adjusted=true] [--steps 10000] [--transitions 4096]

For each finished run of each method that kept its model (``results/<study>/runs/<task>/<run>/model.zip``): the model
plays ``--steps`` env steps with its own exploration noise into SB3's ``HerReplayBuffer`` (no gradient step; every
episode seeded from the run's seed, ``SeededResets``). Then ``--transitions`` of the stored transitions, drawn at
random, are each sampled twice in a batch built as ``PrioritizedHerReplayBuffer`` builds its batches (``her_samples``:
a ``her_ratio`` share of it relabelled with a future goal of its episode, which share drawn anew), and each draw
gets the run's own priority from the model's critic (the larger |TD| over twin critics, the one the prioritized
algorithms write back): PER's ``(|TD| + epsilon) ** alpha`` or LAP's
``max(|TD| ** alpha, 1)`` with the constants its buffer took, PER's defaults for a uniform run (what PER would draw
with that critic). Per run:

- *rank correlation*: Spearman's rho between the two draws' priorities over the transitions: how much of a written
  priority belongs to the transition rather than to the goal drawn with it (1: all of it, as without relabelling);
- *spread*: the effective sample size of drawing those transitions in proportion to their first draws' priorities,
  as a share of their count (1: uniform replay; the smaller, the more PER's draws differ from uniform ones);
- *moving*: the share of the transitions in which the achieved goal (on pushing, the object) moves more than 1 mm,
  drawn uniformly and drawn in proportion to those priorities;
- *|TD| > 1*: the share of the first draws whose |TD| exceeds 1, where LAP's priority and Huber loss (kappa 1) part
  from uniform replay and the squared error.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch as th
from matplotlib.figure import Figure
from scipy import stats
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.her import HerReplayBuffer
from tasks import TASKS

from sb3_hybrid_ddpg.priority_tree import _Prioritized
from sb3_hybrid_ddpg.seeding import SeededResets
from sb3_hybrid_ddpg.success_terminal import her_samples

from common import RESULTS, Summary, save, table_head

ALGOS: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3}
#: PER's constants as its buffers default them.
PER = {p.name: p.default for p in inspect.signature(_Prioritized.__init__).parameters.values() if p.default != p.empty}
#: The achieved goal moves in a transition when it changes by more than this (metres).
MOVED = 1e-3


def play(run: Path, steps: int) -> Any:
    """The run's final model after ``steps`` env steps of its noisy policy into an SB3 ``HerReplayBuffer``."""
    info = json.loads((run / "run.json").read_text())
    her_keys = set(inspect.signature(HerReplayBuffer.__init__).parameters)
    her_kwargs = {k: v for k, v in info["hyperparams"]["replay_buffer_kwargs"].items() if k in her_keys}
    # Seeded episodes: panda-gym's would otherwise follow the seed for the first episode only (SeededResets).
    env = DummyVecEnv([lambda: SeededResets(gym.make(info["env_id"], **info["hyperparams"].get("env_kwargs", {})))])
    replaced = {"replay_buffer_class": HerReplayBuffer, "replay_buffer_kwargs": her_kwargs, "buffer_size": steps}
    replaced |= {"learning_starts": 0, "gradient_steps": 0, "tensorboard_log": None}  # the policy acts, none learns
    model = ALGOS[info["algo"]].load(run / "model.zip", env=env, custom_objects=replaced, device="cpu")
    model.set_random_seed(info["seed"])
    model.learn(steps, reset_num_timesteps=True)
    return model


def constants_of(run: Path) -> dict[str, Any]:
    """The run's prioritized constants (alpha, epsilon, loss_adjusted) as its buffer took them; PER's defaults for a
    run of another buffer."""
    taken = json.loads((run / "run.json").read_text()).get("buffer", {}).get("kwargs", {})
    return {k: taken.get(k, PER[k]) for k in ("alpha", "epsilon", "loss_adjusted")}


def priorities(td: np.ndarray, constants: dict[str, Any]) -> np.ndarray:
    """The buffers' own priority of ``td`` (``_Prioritized.priorities_of``: PER's or LAP's) under ``constants``."""
    return _Prioritized.priorities_of(SimpleNamespace(**constants), td)  # type: ignore[arg-type]


def draw(model: Any, transitions: int, rng: np.random.Generator, constants: dict[str, Any]) -> dict[str, np.ndarray]:
    """Two HER draws of ``transitions`` stored transitions (at random, without repeats): their priorities under
    ``constants``, the first draw's |TD|, and whether each transition's achieved goal moves. HER's future goals come
    from the global ``np.random`` (SB3's)."""
    buffer: HerReplayBuffer = model.replay_buffer
    valid = np.flatnonzero(buffer.ep_length > 0)  # transitions of finished episodes, as HER samples
    chosen = rng.choice(valid, size=min(transitions, len(valid)), replace=False)
    rows, envs = np.unravel_index(chosen, buffer.ep_length.shape)  # flat = row * n_envs + env, as the buffers index
    td = [_relabelled_td(model, chosen, rng) for _ in range(2)]
    goal = buffer.observations["achieved_goal"][rows, envs], buffer.next_observations["achieved_goal"][rows, envs]
    moving = np.linalg.norm(goal[1] - goal[0], axis=-1) > MOVED
    first, second = (priorities(t, constants) for t in td)
    return {"first": first, "second": second, "td": td[0], "moving": moving}


def _relabelled_td(model: Any, flat: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The |TD| of each transition at ``flat`` in one HER batch as the prioritized HER buffer builds it
    (``her_samples``: the first ``her_ratio`` share relabelled), the transitions in a random order, so that which of
    them are relabelled is drawn anew."""
    order = rng.permutation(len(flat))
    td = _td(model, her_samples(model.replay_buffer, flat[order]))
    relabelled = int(model.replay_buffer.her_ratio * len(flat))  # the batch is np.roll(flat[order], -relabelled)
    out = np.empty(len(flat))
    out[order] = np.roll(td, relabelled)
    return out


def _td(model: Any, batch: Any) -> np.ndarray:
    """Each sample's |TD|: the larger over the critics, against the algorithm's own target."""
    with th.no_grad():
        next_actions = model.actor_target(batch.next_observations)
        smoothing = getattr(model, "target_policy_noise", 0.0)
        if smoothing:  # TD3's target policy smoothing
            noise = (th.randn_like(next_actions) * smoothing).clamp(-model.target_noise_clip, model.target_noise_clip)
            next_actions = (next_actions + noise).clamp(-1, 1)
        next_q = th.cat(model.critic_target(batch.next_observations, next_actions), dim=1).min(dim=1).values
        target = batch.rewards.flatten() + (1 - batch.dones.flatten()) * model.gamma * next_q
        current = th.cat(model.critic(batch.observations, batch.actions), dim=1)
        return (current - target[:, None]).abs().max(dim=1).values.numpy()


def figures(drawn: dict[str, np.ndarray]) -> dict[str, float]:
    """Rank correlation, spread and moving shares (the module's docstring) of one run's draws."""
    weights = drawn["first"] / drawn["first"].sum()
    return {
        "rank_correlation": float(stats.spearmanr(drawn["first"], drawn["second"]).statistic),
        "spread": float(1 / (len(weights) * np.sum(weights**2))),
        "moving_uniform": float(drawn["moving"].mean()),
        "moving_per": float(weights @ drawn["moving"]),
        "td_above_one": float(np.mean(drawn["td"] > 1)),
    }


def runs_of(study: str, task: str, methods: list[str]) -> list[tuple[str, int, Path]]:
    """Each method's finished runs that kept their model: (method, seed, run folder)."""
    found = []
    for path in sorted((RESULTS / study / task).glob("*.json")):
        record = json.loads(path.read_text())
        folder = RESULTS / study / "runs" / task / path.stem
        if record.get("finished") and record["method"] in methods and (folder / "model.zip").exists():
            found.append((record["method"], record["seed"], folder))
    return found


def plot(rows: list[dict[str, Any]], methods: list[str]) -> Figure:
    methods = [m for m in methods if any(r["method"] == m for r in rows)]
    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    for x, method in enumerate(methods):
        mine = [r for r in rows if r["method"] == method]
        left.scatter([x] * len(mine), [r["rank_correlation"] for r in mine], color="tab:blue")
        right.scatter([x - 0.1] * len(mine), [r["moving_uniform"] for r in mine], color="tab:gray")
        right.scatter([x + 0.1] * len(mine), [r["moving_per"] for r in mine], color="tab:orange")
    for axis, label in ((left, "rank correlation of two draws' priorities"), (right, "share with the object moving")):
        axis.set_xticks(range(len(methods)), methods, fontsize=8)
        axis.set_ylabel(label, fontsize=8)
        axis.set_ylim(0, 1)
    right.legend(["drawn uniformly", "drawn by priority"], fontsize=8)
    return figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", default="replay")
    parser.add_argument("--task", default="PandaPush-v3", choices=sorted(TASKS))
    parser.add_argument("--methods", nargs="+", default=["ddpg_her_per", "ddpg_her", "ddpg_her_per:loss_adjusted=true"])
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--transitions", type=int, default=4096)
    args = parser.parse_args()
    for package in TASKS[args.task].get("packages", []):
        importlib.import_module(package)  # registers the task's env id
    found = runs_of(args.study, args.task, args.methods)
    if not found:
        raise SystemExit(f"no finished run of {', '.join(args.methods)} with a model in {args.study}/{args.task}")
    rows = []
    for method, seed, folder in found:
        model = play(folder, args.steps)
        constants = constants_of(folder)
        drawn = draw(model, args.transitions, np.random.default_rng(seed), constants)
        row = {"method": method, "seed": seed, "loss_adjusted": constants["loss_adjusted"], **figures(drawn)}
        row["success"] = float(np.mean(model.ep_success_buffer)) if model.ep_success_buffer else None
        rows.append(row)
        print(json.dumps(row), flush=True)
    save("her_priorities", {**vars(args), "per": PER, "moved_m": MOVED, "runs": rows}, plot(rows, args.methods))


def priorities_section(answers: Summary) -> list[str]:
    """The table of ``her_priorities.json``: per method, medians over its runs."""
    path = RESULTS / "her_priorities.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    command = (
        f"python -m benchmarks.measure her_priorities --study {data['study']} --task {data['task']} --methods "
        f"{' '.join(data['methods'])} --steps {data['steps']} --transitions {data['transitions']}"
    )
    lines = [
        "## What prioritized HER's priorities carry (her_priorities)",
        "",
        f"`{command}` (commit `{data['commit']}`): each finished run's final model plays {data['steps']:,} steps with "
        f"its exploration noise; {data['transitions']:,} of those transitions, each sampled twice as HER samples them, "
        "with the run's own priority (PER's or LAP's; PER's defaults for uniform HER) from the model's critic. "
        "Medians [range] over runs; what each column means: `benchmarks/measure/her_priorities.py`.",
        "",
        *table_head(
            "| method | runs | rank correlation of two draws | spread of the draws (1: uniform) | object moving, drawn "
            "uniformly | drawn by priority | TD error outside [-1, 1] | success while playing |"
        ),
    ]
    by_method: dict[str, list[dict[str, Any]]] = {}
    for row in data["runs"]:
        by_method.setdefault(row["method"], []).append(row)
    for method, rows in ((m, by_method[m]) for m in data["methods"] if m in by_method):  # the command's order
        cells = [_median_range([r[key] for r in rows]) for key in ("rank_correlation", "spread")]
        keys = ("moving_uniform", "moving_per", "td_above_one")
        cells += [_median_range([100 * r[key] for r in rows], " %") for key in keys]
        cells.append(_median_range([100 * r["success"] for r in rows if r["success"] is not None], " %"))
        lines.append(f"| `{method}` | {len(rows)} | {' | '.join(cells)} |")
    method = data["methods"][0]
    mine = by_method.get(method, [])
    if mine:
        rho, uniform, per = (
            float(np.median([r[k] for r in mine])) for k in ("rank_correlation", "moving_uniform", "moving_per")
        )
        said = (
            f"two draws of a transition agree on its priority with a rank correlation of {rho:.2f}; drawn by those "
            f"priorities, {100 * per:.0f} % of the transitions have the object moving, against {100 * uniform:.0f} % "
            f"drawn uniformly (medians over the {len(mine)} runs of `{method}`)"
        )
        lines += ["", f"With `{method}`'s final critics, {said}."]
        answers.append(
            (
                f"What do prioritized HER's priorities pick out on {data['task']}?",
                said,
                "What prioritized HER's priorities carry (her_priorities)",
            )
        )
    for lap in (m for m in data["methods"] if any(r.get("loss_adjusted") for r in by_method.get(m, []))):
        spread, above = (float(np.median([r[k] for r in by_method[lap]])) for k in ("spread", "td_above_one"))
        lines += [
            "",
            f"`{lap}` (LAP) draws with a spread of {spread:.2f}: {100 * above:.0f} % of its TD errors lie outside "
            "[-1, 1], where alone its priority max(|TD| ** alpha, 1) rises above 1 and its Huber loss parts from the "
            "squared error; inside, the Huber loss is half the squared error (medians over its "
            f"{len(by_method[lap])} runs).",
        ]
    return [*lines, "", "![HER priorities](img/her_priorities.png)", ""]


def _median_range(values: list[float], unit: str = "") -> str:
    if not values:
        return "—"
    digits = 0 if unit else 2
    return f"{np.median(values):.{digits}f}{unit} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


if __name__ == "__main__":
    main()
