"""What a run trains with, checked before anything is built: :func:`~sb3_hybrid_ddpg.runs.train_run`'s arguments and
the rl-zoo3 entry for a new run, its ``run.json``'s for a resumed one; every argument used or refused in one line that
names it."""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from .checkpoints import latest_checkpoint, resumable_run
from .config import ALGOS, VARIANTS, load_hyperparams, normalize_kwargs, resolve_env_id, zoo_dict
from .rundir import check_ours, entries

#: The arguments a resumed run takes from its run.json (those given must match it).
RECORDED = ("algo", "env_id", "variant", "seed", "n_envs", "her")


class RunExistsError(FileExistsError):
    """The output folder already holds files: a run is never overwritten without being asked."""

    def __init__(self, path: Path) -> None:
        super().__init__(f"{path} is not empty: resume its run, overwrite it, or choose another output folder")
        self.path = path


@dataclass
class RunSettings:
    """A run's settings as it trains them (the arguments of :func:`~sb3_hybrid_ddpg.runs.train_run` of that name)."""

    algo: str
    env_id: str
    variant: str
    timesteps: int
    seed: int
    n_envs: int
    her: bool
    hyperparams: dict[str, Any]
    checkpoint_every: int
    eval_episodes: int
    save_replay_buffer: bool
    gym_packages: list[str]
    backend: str
    conf_file: str | Path | None = None
    #: The caller's hyperparams of a new run, checked against the buffer it builds.
    user_overrides: dict[str, Any] = field(default_factory=dict)
    #: The run.json of the run a resume continues; None: a new run.
    run: dict[str, Any] | None = None
    #: A finished run trained on to a larger ``timesteps``.
    extends: bool = False


def new_run(out: Path, overwrite: bool, entry: dict[str, Any] | None, arguments: dict[str, Any]) -> RunSettings:
    """A new run's settings: ``arguments`` over the rl-zoo3 entry (``entry``, or the shipped YAML's for the env)."""
    if overwrite and entries(out):
        check_ours(out)  # before anything else: a folder that is not a run of ours is never touched
    elif entries(out):
        raise RunExistsError(out)
    algo, variant, n_envs = arguments["algo"], arguments["variant"], arguments["n_envs"]
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
    if entry is None and arguments["conf_file"] is not None:
        raise ValueError("conf_file names where entry was read from: pass entry too")
    env_id = resolve_env_id(arguments["env_id"])  # "KukaReach" trains KukaReach-v0, with KukaReach-v0's YAML entry
    user_overrides = dict(arguments["hyperparams"] or {})
    # A caller's entry is checked as overrides are: its rl-zoo3 keys are honoured or refused, never dropped.
    check_overrides({**(entry or {}), **user_overrides}, variant, n_envs)
    hyperparams = {**(load_hyperparams(algo, env_id) if entry is None else entry), **user_overrides}
    settings = {
        **arguments,
        "env_id": env_id,
        "hyperparams": hyperparams,
        "gym_packages": list(arguments["gym_packages"]),
    }
    settings["timesteps"] = arguments["timesteps"] or int(hyperparams["n_timesteps"])
    return _checked(RunSettings(**settings, user_overrides=user_overrides))


def resumed_run(
    out: Path, entry: dict[str, Any] | None, arguments: dict[str, Any], defaults: dict[str, Any]
) -> RunSettings:
    """The settings of the run in ``out`` from its run.json; of ``arguments``, only those left at ``defaults`` or equal
    to the run's, and a larger ``timesteps``, are taken."""
    if entry is not None:
        raise ValueError("entry (--conf-file) starts a run; resume continues with the hyperparameters in run.json")
    run = resumable_run(out, arguments["timesteps"])
    given = {
        k: v for k, v in arguments.items() if k not in ("timesteps", "hyperparams", "save_replay_buffer", "conf_file")
    }
    _check_resume(run, {**given, "gym_packages": list(given["gym_packages"])}, arguments["hyperparams"], defaults)
    gym_packages = run.get("gym_packages", list(arguments["gym_packages"]))
    for package in gym_packages:  # the modules that registered the run's env
        importlib.import_module(package)
    # What the run was started with (runs of 0.1.0 did not record every one: the arguments then).
    settings = RunSettings(
        **{k: run[k] for k in RECORDED},
        timesteps=arguments["timesteps"] or run["timesteps"],
        hyperparams=run["hyperparams"],
        checkpoint_every=run.get("checkpoint_every", arguments["checkpoint_every"]),
        eval_episodes=run.get("eval_episodes", arguments["eval_episodes"]),
        save_replay_buffer=arguments["save_replay_buffer"] or run.get("save_replay_buffer", False),  # may be added
        gym_packages=gym_packages,
        backend=run.get("backend", "sb3"),
        run=run,
        extends=latest_checkpoint(out) is None,
    )
    return _checked(settings)


def _checked(settings: RunSettings) -> RunSettings:
    if settings.variant not in VARIANTS:
        raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {settings.variant!r}")
    return settings


def _check_resume(
    run: dict[str, Any], given: dict[str, Any], hyperparams: dict[str, Any] | None, defaults: dict[str, Any]
) -> None:
    """Refuse, naming them, the arguments given with ``resume`` that differ from the run's own."""

    def same(a: Any, b: Any) -> bool:
        return (tuple(a) == tuple(b)) if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) else a == b

    differ = [
        f"{name}={value!r} (the run's: {run[name]!r})"
        for name, value in given.items()
        if name in run and not same(value, defaults[name]) and not same(value, run[name])
    ]
    recorded = run.get("hyperparams", {})
    changed = sorted(
        k for k, v in (hyperparams or {}).items() if json.loads(json.dumps(v, default=str)) != recorded.get(k)
    )
    if changed:
        differ.append(f"hyperparams {', '.join(changed)} (start a new run to change them)")
    if differ:
        raise ValueError(f"resume continues the run as it was started; these differ: {'; '.join(differ)}")


#: rl-zoo3's route to prioritized replay (its stock algorithm made prioritized), which a per variant's run is already.
PRIORITIZED_CALLBACK = "sb3_hybrid_ddpg.prioritized.PrioritizedReplay"


def check_overrides(overrides: dict[str, Any], variant: str, n_envs: int) -> None:
    """Refuse the rl-zoo3 keys a run would not honour, in one line naming them (never a silent drop)."""
    refused = []
    if overrides.get("n_envs", n_envs) != n_envs:
        refused.append(f"n_envs={overrides['n_envs']!r} (pass n_envs, --n-envs on the command line)")
    normalize_kwargs(overrides)  # its value: one line naming what is wrong
    # The one callback a run honours: the prioritized algorithm, which a per variant trains anyway (PrioritizedReplay).
    taken = overrides.get("callback") == PRIORITIZED_CALLBACK and VARIANTS.get(variant, {}).get("buffer") == "per"
    if overrides.get("callback") and not taken:
        refused.append(
            "callback (pass callbacks in Python, or train with rl-zoo3's train.py; "
            f"{PRIORITIZED_CALLBACK} is taken with --buffer per)"
        )
    wrappers = overrides.get("env_wrapper") or []
    others = [w for w in wrappers if not (isinstance(w, dict) and "sb3_hybrid_ddpg.wrappers.HybridRewardWrapper" in w)]
    if others:
        refused.append(f"env_wrapper {others!r} (only sb3_hybrid_ddpg.wrappers.HybridRewardWrapper's kwargs are read)")
    if len(wrappers) > len(others) and VARIANTS.get(variant, {}).get("zone_shaping") is None:
        refused.append(f"env_wrapper HybridRewardWrapper with variant {variant!r}, which trains on the native reward")
    if refused:
        raise ValueError(f"hyperparams not taken by this run: {'; '.join(refused)}")


def check_buffer_overrides(overrides: dict[str, Any], model: OffPolicyAlgorithm) -> None:
    """Refuse ``replay_buffer_kwargs`` a user passed that the buffer the run built does not take."""
    asked = zoo_dict(overrides.get("replay_buffer_kwargs"))
    dropped = sorted(set(asked) - set(model.replay_buffer_kwargs or {}))
    if dropped:
        name = type(model.replay_buffer).__name__
        raise ValueError(f"replay_buffer_kwargs: {', '.join(dropped)} not taken by {name}, the buffer of this variant")
