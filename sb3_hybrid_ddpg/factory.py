"""The factory: the env and the model of a run, from an rl-zoo3 entry and a variant."""

from __future__ import annotations

import copy
import functools
import inspect
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from .buffers import RewardRankedDictReplayBuffer, RewardRankedReplayBuffer
from .callbacks import RewardTermsCallback
from .config import (
    ALGOS,
    DEFAULT_HER_KWARGS,
    NOISES,
    ZOO_ONLY_KEYS,
    algorithms,
    check_values,
    policy_kwargs_of,
    schedule,
    variant_spec,
    zoo_dict,
)
from .envs.quiet import quiet_output
from .her import EpisodeRankedHerReplayBuffer
from .prioritized import (
    PrioritizedDictReplayBuffer,
    PrioritizedHerReplayBuffer,
    PrioritizedReplayBuffer,
    prioritized,
)
from .ranking import init_parameters
from .seeding import SeededResets
from .success_terminal import SuccessTerminalHerReplayBuffer, check_her_kwargs
from .wrappers import HybridRewardWrapper


def make_env(
    env_id: str,
    variant: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    reward_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | Path | None = None,
    append_monitor: bool = False,
) -> VecEnv:
    """A vectorised env for ``variant``: Monitor outside the reward wrapper, so it reports the trained return.

    :param monitor_dir: write ``<rank>.monitor.csv`` files there (what SB3's ``results_plotter`` and
        rl-zoo3's plot scripts read)
    :param append_monitor: append to existing monitor files (a resumed run) instead of starting them anew
    """
    shaping = variant_spec(variant)["zone_shaping"]
    if not (isinstance(n_envs, int) and n_envs >= 1):
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    env_kwargs = dict(env_kwargs or {})

    def make(rank: int) -> gym.Env:
        with quiet_output(stderr=False):  # PyBullet envs of other packages print their options once per env
            env = gym.make(env_id, **env_kwargs)
        env = SeededResets(env)  # every episode from the seed, not the first alone (panda-gym: seeding.py)
        if shaping is not None:
            env = HybridRewardWrapper(env, **{**(reward_kwargs or {}), "zone_shaping": shaping})
        if seed is not None:
            env.action_space.seed(seed + rank)  # as SB3's make_vec_env does; the env is seeded at its first reset
        filename = None if monitor_dir is None else str(Path(monitor_dir) / f"{rank}.monitor.csv")
        info_keywords = ("is_success",) if "is_success" in _info_keys(env) else ()
        started = _monitor_start(filename) if append_monitor and filename else None
        monitor = Monitor(env, filename, info_keywords=info_keywords, override_existing=not append_monitor)
        if started is not None:  # a resumed run: its rows' times continue from the run's start, as load_results sorts
            monitor.t_start = started
        return monitor

    vec_env = DummyVecEnv([functools.partial(make, rank) for rank in range(n_envs)])
    vec_env.seed(seed)
    return vec_env


def _monitor_start(filename: str) -> float | None:
    """``t_start`` of an existing ``monitor.csv`` (its first line is ``#`` and a JSON header), else None."""
    try:
        with open(filename) as file:
            return float(json.loads(file.readline().removeprefix("#"))["t_start"])
    except (OSError, ValueError, KeyError):
        return None


def _info_keys(env: gym.Env) -> tuple[str, ...]:
    """The info keys an env reports: declared in ``metadata["info_keys"]``, or ``is_success`` for goal envs."""
    declared = tuple(env.metadata.get("info_keys", ()))
    goal = isinstance(env.observation_space, gym.spaces.Dict) and "desired_goal" in env.observation_space.spaces
    return (*declared, "is_success") if goal else declared


def build_model(
    algo: str,
    env: VecEnv,
    variant: str,
    hyperparams: dict[str, Any],
    seed: int | None = None,
    tensorboard_log: str | None = None,
    verbose: int = 0,
    her: bool = False,
    backend: str = "sb3",
) -> OffPolicyAlgorithm:
    """Stock SB3 ``algo`` configured from an rl-zoo3 entry, with the variant's buffer.

    :param her: HER (goal-conditioned envs): SB3's ``HerReplayBuffer`` for the variants with the stock buffer
        (:class:`~sb3_hybrid_ddpg.success_terminal.SuccessTerminalHerReplayBuffer` when the entry's
        ``replay_buffer_kwargs`` set ``terminate_on_success``),
        :class:`~sb3_hybrid_ddpg.her.EpisodeRankedHerReplayBuffer` for the ranked ones; an entry whose
        ``replay_buffer_class`` is ``HerReplayBuffer`` uses HER too
    :param backend: ``sb3``, or ``sbx``: SBX's class of ``algo`` (JAX) with the same buffer and entry
    """
    check_values(hyperparams)
    cls = algo_class(algo, variant, backend)
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(
            f"{ALGOS[algo].__name__} needs a continuous (Box) action space; this env's is {env.action_space}"
        )
    # A deep copy: SB3 writes into policy_kwargs (DDPG sets n_critics), which must not reach the caller's entry.
    kwargs = copy.deepcopy({k: v for k, v in hyperparams.items() if k not in ZOO_ONLY_KEYS})
    dict_obs = isinstance(env.observation_space, gym.spaces.Dict)
    policy = policy_name(hyperparams, env)
    if "policy_kwargs" in kwargs:  # rl-zoo3's string form, "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"
        kwargs["policy_kwargs"] = policy_kwargs_of(kwargs["policy_kwargs"])
        if backend == "sbx" and "activation_fn" in kwargs["policy_kwargs"]:
            kwargs["policy_kwargs"]["activation_fn"] = _flax_activation(kwargs["policy_kwargs"]["activation_fn"])
    if isinstance(kwargs.get("train_freq"), list):  # YAML has no tuples; SB3 takes (n, "episode") as a tuple only
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if isinstance(kwargs.get("learning_rate"), str):
        kwargs["learning_rate"] = schedule("learning_rate", kwargs["learning_rate"])
    if hyperparams.get("noise_type"):  # rl-zoo3's two kinds, with its default scale
        n_actions = env.action_space.shape[-1]
        std = float(hyperparams.get("noise_std", 0.1))
        noise = NOISES[hyperparams["noise_type"]]
        kwargs["action_noise"] = noise(np.zeros(n_actions), std * np.ones(n_actions))
    entry_her = hyperparams.get("replay_buffer_class") == "HerReplayBuffer"
    entry_buffer_kwargs = zoo_dict(hyperparams.get("replay_buffer_kwargs"))
    ranked, per = (variant_spec(variant)["buffer"] == kind for kind in ("ranked", "per"))
    if her and not (dict_obs and "desired_goal" in env.observation_space.spaces):  # type: ignore[attr-defined]
        raise ValueError("her needs a goal-conditioned env (a Dict observation with 'desired_goal')")
    if her or entry_her:
        # HER's kwargs (the entry's, or rl-zoo3's defaults), with the ranked buffer's constants where ranked.
        buffer_kwargs = dict(entry_buffer_kwargs) if entry_her else {**DEFAULT_HER_KWARGS, **entry_buffer_kwargs}
        if variant_spec(variant)["zone_shaping"] is not None:
            buffer_kwargs["copy_info_dict"] = True  # the hybrid reward's compute_reward needs the step infos
        if ranked:
            buffer_class: type = EpisodeRankedHerReplayBuffer
        elif per:
            buffer_class = PrioritizedHerReplayBuffer
        elif "terminate_on_success" in buffer_kwargs or "success_threshold" in buffer_kwargs:
            buffer_class = SuccessTerminalHerReplayBuffer
        else:
            buffer_class = HerReplayBuffer
    elif ranked:
        buffer_class, buffer_kwargs = (
            (RewardRankedDictReplayBuffer if dict_obs else RewardRankedReplayBuffer),
            entry_buffer_kwargs,
        )
    elif per:
        buffer_class = PrioritizedDictReplayBuffer if dict_obs else PrioritizedReplayBuffer
        buffer_kwargs = entry_buffer_kwargs
    else:
        buffer_class, buffer_kwargs = ReplayBuffer, entry_buffer_kwargs  # SB3 picks the Dict twin itself
    # The variant's buffer takes its own keys; an entry's keys of another buffer (HER's, the ranked buffer's) stay out.
    taken = {k: v for k, v in buffer_kwargs.items() if k in buffer_keywords(buffer_class)}
    if issubclass(buffer_class, HerReplayBuffer):
        check_her_kwargs(taken)
        _check_her_start(hyperparams, env)
    if buffer_class is not ReplayBuffer:
        kwargs["replay_buffer_class"] = buffer_class
    if taken or buffer_class is not ReplayBuffer:
        kwargs["replay_buffer_kwargs"] = taken
    # A key no buffer here takes is a typo, never dropped (the other buffers' keys belong to the entry's own buffer).
    unknown = sorted(set(entry_buffer_kwargs) - set().union(*map(buffer_keywords, BUFFERS)))
    if unknown:
        raise ValueError(f"replay_buffer_kwargs: unknown key(s) {', '.join(unknown)}; the buffers take {_known_keys()}")
    n_steps = kwargs.get("n_steps", 1)
    if n_steps != 1 and kwargs.get("replay_buffer_class") not in (None, HerReplayBuffer):
        name = kwargs["replay_buffer_class"].__name__
        raise ValueError(f"n_steps must be 1 with {name} (SB3 would ignore it), got {n_steps!r}")
    unknown = sorted(set(kwargs) - set(inspect.signature(cls).parameters))
    if unknown:  # SBX's classes take fewer arguments than SB3's (no optimize_memory_usage)
        raise ValueError(f"{backend}'s {cls.__name__} takes no {', '.join(unknown)}")
    if policy not in cls.policy_aliases:
        raise ValueError(f"{backend}'s {cls.__name__} has no {policy} (it has {', '.join(cls.policy_aliases)})")
    try:
        return cls(policy, env, seed=seed, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs)
    except AssertionError as error:  # SB3 checks a policy against the spaces by assert (CnnPolicy on a vector, say)
        first = str(error).strip().splitlines()[0] if str(error).strip() else "an assertion failed"
        raise ValueError(
            f"{ALGOS[algo].__name__} with policy {policy!r} cannot be built for this env: {first[:160]}"
        ) from error


def algo_class(algo: str, variant: str, backend: str = "sb3") -> type[OffPolicyAlgorithm]:
    """The class that trains ``algo`` in ``variant``: the backend's, made
    :func:`~sb3_hybrid_ddpg.prioritized.prioritized` where the variant's buffer is PER (its loss weighted, its
    priorities written back), which SB3's classes only can be."""
    cls = algorithms(backend)[algo]
    if variant_spec(variant)["buffer"] != "per":
        return cls
    if backend != "sb3":
        raise ValueError(f"variant {variant} (PER) needs the sb3 backend: {backend}'s jitted losses take no weights")
    return prioritized(cls)


def _flax_activation(activation: type) -> Any:
    """rl-zoo3's torch activation (``nn.ReLU``) as SBX's policies take it: the flax function of the same name."""
    import flax.linen

    function = getattr(flax.linen, activation.__name__.lower(), None)
    if function is None:
        raise ValueError(f"policy_kwargs.activation_fn: flax has no {activation.__name__.lower()} for the sbx backend")
    return function


#: The replay buffers build_model chooses from, whose keyword arguments it knows.
BUFFERS = (
    ReplayBuffer,
    RewardRankedReplayBuffer,
    RewardRankedDictReplayBuffer,
    PrioritizedReplayBuffer,
    PrioritizedDictReplayBuffer,
    PrioritizedHerReplayBuffer,
    HerReplayBuffer,
    SuccessTerminalHerReplayBuffer,
    EpisodeRankedHerReplayBuffer,
)


#: Set by OffPolicyAlgorithm._setup_model itself (optimize_memory_usage from the algorithm's own argument).
_SET_BY_SB3 = {"self", "args", "kwargs", "buffer_size", "observation_space", "action_space", "device", "n_envs", "env"}
_SET_BY_SB3 |= {"optimize_memory_usage"}


def buffer_keywords(cls: type) -> set[str]:
    """The keyword arguments ``cls`` takes in ``replay_buffer_kwargs``: its own and its SB3 bases'."""
    return {p.name for p in init_parameters(cls)} - _SET_BY_SB3


def _known_keys() -> str:
    return ", ".join(sorted(set().union(*map(buffer_keywords, BUFFERS))))


def _check_her_start(hyperparams: dict[str, Any], env: VecEnv) -> None:
    """HER samples goals only from finished episodes: SB3 fails mid-training if the first gradient step comes
    before the first episode can end ("Unable to sample before the end of the first episode")."""
    limit = _episode_limit(env.envs[0]) if hasattr(env, "envs") else None
    learning_starts = hyperparams.get("learning_starts", 100)
    # Each of the n envs has taken learning_starts / n + 1 steps when the first gradient step comes.
    if limit is not None and learning_starts // env.num_envs + 1 < limit:
        least = (limit - 1) * env.num_envs
        raise ValueError(
            f"learning_starts must be >= {least} with HER here (episodes of {limit} steps x {env.num_envs} envs: "
            f"HER samples goals from finished episodes only), got {learning_starts}"
        )


def _episode_limit(env: gym.Env) -> int | None:
    """The step limit of ``env``'s ``TimeLimit`` wrapper, or None if it has none."""
    layer: Any = env
    while layer is not None:
        if isinstance(layer, gym.wrappers.TimeLimit):
            return int(layer._max_episode_steps)
        layer = getattr(layer, "env", None)
    return None


def policy_name(hyperparams: dict[str, Any], env: VecEnv) -> str:
    """The policy the entry asks for, as SB3 builds it on ``env``: ``MultiInputPolicy`` for a ``Dict``
    observation whatever the entry says (rl-zoo3's ``MlpPolicy`` entries), refused on a flat one."""
    policy = hyperparams.get("policy", "MlpPolicy")
    dict_obs = isinstance(env.observation_space, gym.spaces.Dict)
    if dict_obs and policy == "MlpPolicy":
        return "MultiInputPolicy"
    if policy == "MultiInputPolicy" and not dict_obs:
        raise ValueError(f"policy MultiInputPolicy needs a Dict observation; this env's is {env.observation_space}")
    return str(policy)


def default_callbacks() -> list[BaseCallback]:
    return [RewardTermsCallback()]
