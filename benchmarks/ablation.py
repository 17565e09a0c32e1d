"""The paper's ablation (Table 1, Figs. 11-14) on KukaReach-v0, over seeds, in parallel workers, resumable.

    python benchmarks/ablation.py --quick          # smoke run, minutes
    python benchmarks/ablation.py                  # default: 9 methods x 5 seeds x 15k steps, ~2.3 h on 2 cores
    python benchmarks/ablation.py --full           # the paper's 5,000 training episodes, for more cores
    python benchmarks/ablation.py --methods original ranked --seeds 0 1 2 --timesteps 15000

Each run trains one method with one seed and, every ``eval_every`` steps, runs ``eval_episodes``
deterministic test episodes on the method's native env (test seeds 10,000 + i, at most ``test_max_steps``
steps, the training episodes' limit); at the ``checkpoints`` (the Table 1 analogue) it runs
``checkpoint_episodes`` instead. Training stops at ``timesteps`` or after ``episodes`` training episodes.
Its curve is written to ``results/<name>/<method>_seed<seed>.json`` after every evaluation; a finished
run is skipped when the command is run again. The runs go through Ray (``grid.py``: ``--workers`` at a time
here, or ``--address`` of a cluster). Jobs are ordered seed by seed, so that all methods share the machine's
load alike. ``benchmarks/report.py`` turns the results into docs/benchmarks.md.
``<method>:<key>=<value>,...`` runs a method with other buffer kwargs or hyperparameters (the sweeps).
"""

from __future__ import annotations

import argparse
from typing import Any

from tasks import (
    BUFFER_KEYS,
    REWARD_KEYS,
    REWARD_PROBES,
    SAFE,
    buffer_overrides,
    file_stem,
    refuse_reward_keys,
    refuse_unknown,
    split_method,
)
from tasks import METHODS as TASK_METHODS

from sb3_hybrid_ddpg.envs.realism import ArmModel

import grid
from common import RESULTS

#: The ablation's names for the registry's methods (tasks.METHODS), kept since stored records and commands use them:
#: the 2 x 2 ablation and the hover-trap-free reward, DDPG + HER and its episode-ranked buffer.
ALIASES = {
    "original": "ddpg",
    "hybrid": "ddpg_hybrid",
    "ranked": "ddpg_ranked",
    "paper": "ddpg_paper",
    "potential": "ddpg_potential",
    "hybrid_potential": "ddpg_hybrid_potential",
    "her": "ddpg_her",
    "her_ranked": "ddpg_her_ranked",
}
#: method -> (algo, variant, env id): every registry method but the HER-safe and reward-probe ones (cross_task.py's
#: own), on KukaReach-v0 or, with HER, on its goal form KukaReachGoal-v0.
METHODS: dict[str, tuple[str, str, str]] = {
    name: (algo, variant, "KukaReachGoal-v0" if her else "KukaReach-v0")
    for name, (algo, variant, her) in [
        *((name, spec) for name, spec in TASK_METHODS.items() if name not in SAFE | set(REWARD_PROBES)),
        *((alias, TASK_METHODS[name]) for alias, name in ALIASES.items()),
    ]
}
ABLATION = ["original", "hybrid", "ranked", "paper", "potential"]
PEERS = ["her", "td3", "sac"]
EXTENSIONS = ["td3_ranked"]
#: Overrides that go to the env (``original:reward_type=sparse``: the sparse baseline) and to the hybrid reward
#: (``hybrid:use_sparse=false``: the term-by-term study).
#: ``ranked:end_on_success=false,arm_preset=randomized``: reach and hold, trained under the sensor model's preset.
#: ``ranked:control_mode=ee,max_ee_step=0.01``: Cartesian control, its step; ``her:robot=xarm6``: another arm.
ENV_KEYS = {"reward_type", "end_on_success", "arm_preset", "control_mode", "max_ee_step", "max_joint_step", "robot"}
ENV_KEYS |= set(ArmModel.options())
#: The env keys that shape the policy's spaces and what its action means: kept in every test env of the method.
POLICY_ENV_KEYS = ("control_mode", "max_ee_step", "max_joint_step", "robot")
#: ``her:timesteps=15000``: this method's own budget (a wall-clock reference that need not run the whole study).
RUN_KEYS = {"timesteps"}
_TEST = {"test_max_steps": 200, "checkpoint_episodes": 1000}
CONFIGS: dict[str, dict[str, Any]] = {
    "quick": {
        **_TEST,
        "timesteps": 1500,
        "eval_every": 500,
        "eval_episodes": 5,
        "checkpoints": [500, 1000, 1500],
        "checkpoint_episodes": 20,
        "seeds": [0, 1],
    },
    "default": {
        **_TEST,
        "timesteps": 15000,
        "eval_every": 2500,
        "eval_episodes": 50,
        "checkpoints": [5000, 10000, 15000],
        "seeds": [0, 1, 2, 3, 4],
    },
    "full": {
        **_TEST,
        "timesteps": 200000,
        "episodes": 5000,
        "eval_every": 5000,
        "eval_episodes": 100,
        "checkpoints": [25000, 50000, 100000],
        "seeds": [0, 1, 2, 3, 4],
    },
}


def parse_method(method: str) -> tuple[str, str, str, dict[str, Any]]:
    """A method's algo, variant, env id and overrides (``tasks.split_method``)."""
    name, overrides = split_method(method)
    if name not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, optionally with :key=value,...; got {method!r}")
    return (*METHODS[name], overrides)


def configure(method: str) -> tuple[str, str, str, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """A method's algo, variant, env id, hyperparameters, env kwargs and reward kwargs, overrides applied."""
    from sb3_hybrid_ddpg.config import VARIANTS, load_hyperparams, reward_kwargs_of, zoo_dict

    algo, variant, env_id, overrides = parse_method(method)
    hp = load_hyperparams(algo, env_id)
    buffer_kwargs = buffer_overrides(variant, env_id == "KukaReachGoal-v0", dict(overrides))
    if buffer_kwargs:
        hp["replay_buffer_kwargs"] = {**zoo_dict(hp.get("replay_buffer_kwargs")), **buffer_kwargs}
    # gamma is the algorithm's and the potential shaping's; the env's keys go to gym.make, the reward's to the wrapper
    # (none under the native reward, where a wrapper's kwargs are refused).
    hybrid = VARIANTS[variant]["zone_shaping"] is not None
    # The env's keys are the env's, end_on_success too (the hybrid reward has a key of that name; here it is the task's).
    refuse_reward_keys(method, variant, {k: v for k, v in overrides.items() if k not in ENV_KEYS})
    reward_kwargs = (
        {**reward_kwargs_of(hp), **{k: v for k, v in overrides.items() if k in REWARD_KEYS - ENV_KEYS}}
        if hybrid
        else {}
    )
    env_kwargs = {**(hp.get("env_kwargs") or {}), **{k: v for k, v in overrides.items() if k in ENV_KEYS}}
    hp.update(
        {k: v for k, v in overrides.items() if k not in BUFFER_KEYS | ENV_KEYS | RUN_KEYS | (REWARD_KEYS - {"gamma"})}
    )
    return algo, variant, env_id, hp, env_kwargs, reward_kwargs


def job(method: str, seed: int, config: dict[str, Any]) -> dict[str, Any]:
    """The grid job (``grid.train_curve``) of one method and seed."""
    algo, variant, env_id, hp, env_kwargs, reward_kwargs = configure(method)
    return {
        "name": f"{file_stem(method)}_seed{seed}",
        "method": method,
        "algo": algo,
        "variant": variant,
        "env_id": env_id,
        "seed": seed,
        "hyperparams": hp,
        "env_kwargs": env_kwargs,
        # Tested on the nominal env, observed as the policy trained: the pending actions of observe_actions.
        "test_env_kwargs": observation_kwargs(env_kwargs),
        "reward_kwargs": reward_kwargs,
        "config": {**config, **{k: v for k, v in parse_method(method)[3].items() if k in RUN_KEYS}},
    }


def observation_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env keywords that shape what the policy observes and what its action means (``observe_actions``, itself or
    from ``arm_preset``; :data:`POLICY_ENV_KEYS`)."""
    from sb3_hybrid_ddpg.envs.realism import PRESETS

    preset = PRESETS.get(env_kwargs.get("arm_preset") or "", {})
    observe = env_kwargs.get("observe_actions", preset.get("observe_actions", 0))
    return {
        **({"observe_actions": observe} if observe else {}),
        **{k: env_kwargs[k] for k in POLICY_ENV_KEYS if k in env_kwargs},
    }


def run(args: argparse.Namespace) -> None:
    """The runs of ``args.methods`` x seeds under the protocol of ``args`` (a preset, then its flags), in
    ``results/<args.study>/``."""
    config = dict(CONFIGS["quick" if args.quick else "full" if args.full else "default"])
    if args.seeds:
        config["seeds"] = args.seeds
    if args.timesteps:
        # Three checkpoints: a quarter, half and all of the budget.
        config.update(timesteps=args.timesteps, checkpoints=[args.timesteps // 4, args.timesteps // 2, args.timesteps])
    for key in ("eval_every", "eval_episodes", "checkpoint_episodes"):
        if getattr(args, key):
            config[key] = getattr(args, key)
    refuse_unknown(args.methods, METHODS)
    jobs = [job(method, seed, config) for seed in config["seeds"] for method in args.methods]
    # One folder, many invocations: the methods accumulate; the config is the latest's (each record keeps its own
    # command, commit and config).
    grid.launch(
        RESULTS / args.study, jobs, {"config": config}, {"methods": list(args.methods)}, args.address, args.workers
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--methods", nargs="+", default=ABLATION + PEERS + EXTENSIONS, help="default: all")
    parser.add_argument("--seeds", nargs="+", type=int)
    parser.add_argument("--timesteps", type=int)
    parser.add_argument("--eval-every", type=int, help="env steps between test evaluations")
    parser.add_argument("--eval-episodes", type=int, help="test episodes per evaluation between checkpoints")
    parser.add_argument("--checkpoint-episodes", type=int, help="test episodes at each of the three checkpoints")
    parser.add_argument("--name", dest="study", default="ablation", help="results folder under benchmarks/results/")
    grid.add_arguments(parser)
    run(parser.parse_args())


if __name__ == "__main__":
    main()
