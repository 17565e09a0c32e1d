"""Train and evaluate stock SB3 algorithms with the paper's parts, from rl-zoo3-style hyperparameters."""

from __future__ import annotations

import copy
import functools
import inspect
import itertools
import json
import math
import os
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from .buffers import RewardRankedDictReplayBuffer, RewardRankedReplayBuffer
from .callbacks import RewardTermsCallback
from .envs.quiet import quiet_output
from .her import EpisodeRankedHerReplayBuffer, SuccessTerminalHerReplayBuffer, check_her_kwargs
from .prioritized import (
    PrioritizedDictReplayBuffer,
    PrioritizedHerReplayBuffer,
    PrioritizedReplayBuffer,
    prioritized,
)
from .rundir import RunError
from .wrappers import HybridRewardWrapper, goal_distance

ALGOS: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}
#: The ablation variants: which reward (None = the env's native dense -d) and which buffer (SB3's, the paper's ranked
#: one, or prioritized replay by TD error, PER: :mod:`sb3_hybrid_ddpg.prioritized`).
VARIANTS: dict[str, dict[str, Any]] = {
    "original": {"zone_shaping": None, "buffer": "sb3"},
    "hybrid": {"zone_shaping": "paper", "buffer": "sb3"},
    "ranked": {"zone_shaping": None, "buffer": "ranked"},
    "paper": {"zone_shaping": "paper", "buffer": "ranked"},
    "potential": {"zone_shaping": "potential", "buffer": "ranked"},
    "hybrid_potential": {"zone_shaping": "potential", "buffer": "sb3"},
    "per": {"zone_shaping": None, "buffer": "per"},
    "hybrid_per": {"zone_shaping": "paper", "buffer": "per"},
    "hybrid_potential_per": {"zone_shaping": "potential", "buffer": "per"},
}
#: The variants' two axes by name (``--reward`` / ``--buffer``): the zone shaping of the hybrid reward (None: the env's
#: own reward) and the buffer; each (reward, buffer) pair is one variant.
REWARDS: dict[str, str | None] = {"native": None, "hybrid": "paper", "hybrid-potential": "potential"}
BUFFER_KINDS = ("sb3", "ranked", "per")


def variant_of(reward: str | None = None, buffer: str | None = None, variant: str | None = None) -> str:
    """The variant named by its axes, the others as in ``variant`` (default ``ranked``); refused if they disagree."""
    base = _variant(variant or "ranked")
    axes = {
        "zone_shaping": base["zone_shaping"] if reward is None else REWARDS[reward],
        "buffer": base["buffer"] if buffer is None else buffer,
    }
    name = next(n for n, spec in VARIANTS.items() if spec == axes)
    if variant is not None and name != variant:
        reward_name = next(k for k, v in REWARDS.items() if v == base["zone_shaping"])
        own = f"reward {reward_name} with buffer {base['buffer']}"
        asked = ", ".join(f"{axis} {value}" for axis, value in (("reward", reward), ("buffer", buffer)) if value)
        raise ValueError(
            f"variant {variant} is {own}; {asked} with it would be variant {name}: give the variant or the axes, "
            "not both"
        )
    return name


#: HER's settings where the rl-zoo3 entry has none (rl-zoo3's own for the goal-conditioned reach tasks).
DEFAULT_HER_KWARGS: dict[str, Any] = {"goal_selection_strategy": "future", "n_sampled_goal": 4}
# Keys of the rl-zoo3 entries that this module translates itself instead of passing to the algorithm.
_ZOO_ONLY_KEYS = {
    "n_timesteps",
    "policy",
    "env_wrapper",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "noise_type",
    "noise_std",
    "env_kwargs",
    "monitor_kwargs",
    "n_envs",
    "normalize",
    "callback",
}


def resolve_env_id(env_id: str) -> str:
    """The id ``gym.make(env_id)`` makes: an unversioned id (``KukaReach``) is its latest version's, whose YAML
    entry a run then trains with; an unknown id raises Gymnasium's own error naming it."""
    from gymnasium.envs.registration import find_highest_version, get_env_id, parse_env_id

    if env_id in gym.registry:
        return env_id
    namespace, name, version = parse_env_id(env_id)
    latest = find_highest_version(namespace, name) if version is None else None
    if latest is not None:
        return get_env_id(namespace, name, latest)
    gym.spec(env_id)  # raises gymnasium.error.Error, with its suggestions
    return env_id


def load_hyperparams(algo: str, env_id: str = "KukaReach-v0") -> dict[str, Any]:
    """The shipped rl-zoo3 entry ``hyperparams/<algo>.yml`` for ``env_id``.

    An env id the file does not name gets its ``default`` entry without the Kuka-specific ``env_kwargs``
    (its episode limit), so the env's own registration decides.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
    # The top-level hyperparams/ folder, installed as the data package sb3_hybrid_ddpg.hyperparams.
    entries = yaml.safe_load((resources.files("sb3_hybrid_ddpg.hyperparams") / f"{algo}.yml").read_text())
    if env_id in entries:
        return dict(entries[env_id])
    return {k: v for k, v in entries["default"].items() if k != "env_kwargs"}


def reward_kwargs_of(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The ``HybridRewardWrapper`` kwargs of an rl-zoo3 entry's ``env_wrapper`` (empty if none)."""
    for wrapper in hyperparams.get("env_wrapper") or []:
        if isinstance(wrapper, dict) and "sb3_hybrid_ddpg.wrappers.HybridRewardWrapper" in wrapper:
            return dict(wrapper["sb3_hybrid_ddpg.wrappers.HybridRewardWrapper"] or {})
    return {}


#: The file of a run's observation statistics (``VecNormalize.save``), beside ``model.zip``: rl-zoo3's name.
NORMALIZATION = "vecnormalize.pkl"


def normalize_kwargs(hyperparams: dict[str, Any]) -> dict[str, Any] | None:
    """The ``VecNormalize`` keywords of an rl-zoo3 entry's ``normalize`` (None: the observations go in as they are).

    As rl-zoo3 reads it: ``true`` (SB3's defaults: observations and rewards), or a dict or rl-zoo3's string form
    (``"{'norm_obs': True, 'norm_reward': False}"``) of ``VecNormalize``'s keywords; its ``gamma`` is the entry's.
    """
    value = hyperparams.get("normalize", False)
    if value is False or value is None:
        return None
    try:
        kwargs = {} if value is True else zoo_dict(value)
    except ValueError as error:
        raise ValueError(f"normalize must be true, false or VecNormalize's keywords: {error}") from None
    taken = set(inspect.signature(VecNormalize.__init__).parameters) - {"self", "venv"}
    unknown = sorted(set(kwargs) - taken)
    if unknown:
        raise ValueError(
            f"normalize: {', '.join(unknown)} not taken by VecNormalize (it takes {', '.join(sorted(taken))})"
        )
    if "gamma" in hyperparams:
        kwargs["gamma"] = hyperparams["gamma"]
    return kwargs


def act(model: Any, observation: Any) -> np.ndarray:
    """``model``'s deterministic action, the observation normalised first where it trained on ``VecNormalize``'s
    (:meth:`~stable_baselines3.common.base_class.BaseAlgorithm.get_vec_normalize_env`)."""
    normalizer = model.get_vec_normalize_env() if hasattr(model, "get_vec_normalize_env") else None
    if normalizer is not None:
        observation = normalizer.normalize_obs(observation)
    return model.predict(observation, deterministic=True)[0]


def load_model(model_path: str | Path, algo: str, env: Any) -> Any:
    """A saved model on ``env`` (SB3 checks the spaces; a HER model needs an env to load), with the observation
    statistics of ``vecnormalize.pkl`` beside it where the run normalised (frozen: testing does not update them)."""
    model_path = Path(model_path)
    statistics = model_path.with_name(NORMALIZATION)
    if statistics.is_file():
        env = VecNormalize.load(str(statistics), env)
        env.training, env.norm_reward = False, False
    try:
        return ALGOS[algo].load(model_path, env=env, device="cpu")
    except Exception as error:
        raise RunError(f"cannot load {model_path} as an SB3 {algo.upper()} model: {error}") from error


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
    shaping = _variant(variant)["zone_shaping"]
    if not (isinstance(n_envs, int) and n_envs >= 1):
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    env_kwargs = dict(env_kwargs or {})

    def make(rank: int) -> gym.Env:
        with quiet_output(stderr=False):  # PyBullet envs of other packages print their options once per env
            env = gym.make(env_id, **env_kwargs)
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
) -> OffPolicyAlgorithm:
    """Stock SB3 ``algo`` configured from an rl-zoo3 entry, with the variant's buffer.

    :param her: HER (goal-conditioned envs): SB3's ``HerReplayBuffer`` for the variants with the stock buffer
        (:class:`~sb3_hybrid_ddpg.her.SuccessTerminalHerReplayBuffer` when the entry's ``replay_buffer_kwargs``
        set ``terminate_on_success``), :class:`~sb3_hybrid_ddpg.her.EpisodeRankedHerReplayBuffer` for the ranked
        ones; an entry whose ``replay_buffer_class`` is ``HerReplayBuffer`` uses HER too
    """
    _check_values(hyperparams)
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(
            f"{ALGOS[algo].__name__} needs a continuous (Box) action space; this env's is {env.action_space}"
        )
    # A deep copy: SB3 writes into policy_kwargs (DDPG sets n_critics), which must not reach the caller's entry.
    kwargs = copy.deepcopy({k: v for k, v in hyperparams.items() if k not in _ZOO_ONLY_KEYS})
    dict_obs = isinstance(env.observation_space, gym.spaces.Dict)
    policy = policy_name(hyperparams, env)
    if "policy_kwargs" in kwargs:  # rl-zoo3's string form, "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"
        kwargs["policy_kwargs"] = policy_kwargs_of(kwargs["policy_kwargs"])
    if isinstance(kwargs.get("train_freq"), list):  # YAML has no tuples; SB3 takes (n, "episode") as a tuple only
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if isinstance(kwargs.get("learning_rate"), str):
        kwargs["learning_rate"] = _schedule("learning_rate", kwargs["learning_rate"])
    if hyperparams.get("noise_type"):  # rl-zoo3's two kinds, with its default scale
        n_actions = env.action_space.shape[-1]
        std = float(hyperparams.get("noise_std", 0.1))
        noise = NOISES[hyperparams["noise_type"]]
        kwargs["action_noise"] = noise(np.zeros(n_actions), std * np.ones(n_actions))
    entry_her = hyperparams.get("replay_buffer_class") == "HerReplayBuffer"
    entry_buffer_kwargs = zoo_dict(hyperparams.get("replay_buffer_kwargs"))
    ranked, per = (_variant(variant)["buffer"] == kind for kind in ("ranked", "per"))
    if her and not (dict_obs and "desired_goal" in env.observation_space.spaces):  # type: ignore[attr-defined]
        raise ValueError("her needs a goal-conditioned env (a Dict observation with 'desired_goal')")
    if her or entry_her:
        # HER's kwargs (the entry's, or rl-zoo3's defaults), with the ranked buffer's constants where ranked.
        buffer_kwargs = dict(entry_buffer_kwargs) if entry_her else {**DEFAULT_HER_KWARGS, **entry_buffer_kwargs}
        if _variant(variant)["zone_shaping"] is not None:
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
    try:
        return algo_class(algo, variant)(
            policy, env, seed=seed, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs
        )
    except AssertionError as error:  # SB3 checks a policy against the spaces by assert (CnnPolicy on a vector, say)
        first = str(error).strip().splitlines()[0] if str(error).strip() else "an assertion failed"
        raise ValueError(
            f"{ALGOS[algo].__name__} with policy {policy!r} cannot be built for this env: {first[:160]}"
        ) from error


def algo_class(algo: str, variant: str) -> type[OffPolicyAlgorithm]:
    """The class that trains ``algo`` in ``variant``: SB3's, made :func:`~sb3_hybrid_ddpg.prioritized.prioritized`
    where the variant's buffer is PER (its loss weighted, its priorities written back)."""
    return prioritized(ALGOS[algo]) if _variant(variant)["buffer"] == "per" else ALGOS[algo]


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
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" in vars(klass) and klass is not object:
            names |= set(inspect.signature(vars(klass)["__init__"]).parameters)
    return names - _SET_BY_SB3


def _known_keys() -> str:
    return ", ".join(sorted(set().union(*map(buffer_keywords, BUFFERS))))


#: rl-zoo3's ``noise_type`` values.
NOISES: dict[str, type] = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}


def _is_int(value: Any, low: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _is_train_freq(value: Any) -> bool:
    """An int >= 1, or rl-zoo3's / SB3's ``[n, "step" | "episode"]``."""
    if isinstance(value, (list, tuple)):
        return len(value) == 2 and _is_int(value[0], 1) and value[1] in ("step", "episode")
    return _is_int(value, 1)


def _has_layer_sizes(policy_kwargs: Any) -> bool:
    """``policy_kwargs`` (or rl-zoo3's string form) whose ``net_arch`` is a list of layer sizes, or a dict of them."""
    net_arch = zoo_dict(policy_kwargs).get("net_arch", [])
    layers = list(net_arch.values()) if isinstance(net_arch, dict) else [net_arch]
    return all(isinstance(layer, list) and all(_is_int(n, 1) for n in layer) for layer in layers)


def _is_number(value: Any, low: float, high: float, low_open: bool = False) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    return (low < value if low_open else low <= value) and value <= high


#: key -> (check, what it must be): values SB3 would take without a word and then learn nothing from, or fail on
#: deep inside training (after the run folder was made). Keys left out are SB3's own to check.
_VALUE_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "gamma": (lambda v: _is_number(v, 0, 1, low_open=True), "in (0, 1]"),
    # 0 learns nothing; above 1 Adam diverges at once (1e10: NaN actions within a few steps).
    "learning_rate": (
        lambda v: isinstance(v, str) or _is_number(v, 0, 1, low_open=True),
        "a number in (0, 1] or rl-zoo3's 'lin_<initial value>'",
    ),
    "tau": (lambda v: _is_number(v, 0, 1, low_open=True), "in (0, 1]"),
    "batch_size": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "buffer_size": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "learning_starts": (lambda v: _is_int(v, 0), "an integer >= 0"),
    "train_freq": (_is_train_freq, 'an integer >= 1 or [n, "step" | "episode"]'),
    "gradient_steps": (lambda v: v == -1 or _is_int(v, 1), "an integer >= 1, or -1 (as many as env steps)"),
    "noise_type": (lambda v: v is None or v in NOISES, f"one of {', '.join(map(repr, NOISES))} or null"),
    "noise_std": (lambda v: _is_number(v, 0, float("inf")), "a number >= 0"),
    "policy_kwargs": (_has_layer_sizes, "a dict whose net_arch is a list of layer sizes (or a dict of them)"),
}


def _check_values(hyperparams: dict[str, Any]) -> None:
    """Refuse, naming it, a value of :data:`_VALUE_CHECKS` that SB3 would not refuse itself up front, and any
    non-finite number at any depth (JSON's ``Infinity``, YAML's ``.inf`` / ``.nan``)."""
    _check_finite(hyperparams, "")
    for key, (ok, allowed) in _VALUE_CHECKS.items():
        if key in hyperparams and not ok(hyperparams[key]):
            raise ValueError(f"{key} must be {allowed}, got {hyperparams[key]!r}")


def _check_finite(value: Any, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where or 'value'} must be a finite number, got {value!r}")
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        _check_finite(
            item, f"{where}.{key}" if where and isinstance(key, str) else f"{where}[{key}]" if where else str(key)
        )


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


#: What rl-zoo3's string forms of ``policy_kwargs`` may name (its YAML files write ``activation_fn=nn.Tanh``).
_ZOO_NAMES = {"dict": dict, "nn": th.nn, "th": th, "torch": th}


def policy_kwargs_of(value: Any) -> dict[str, Any]:
    """``policy_kwargs`` as SB3 takes them: rl-zoo3's string form evaluated, ``activation_fn: "nn.Tanh"`` resolved."""
    kwargs = zoo_dict(value)
    activation = kwargs.get("activation_fn")
    if isinstance(activation, str):
        try:
            resolved = eval(activation, {"__builtins__": {}, **_ZOO_NAMES})  # "nn.Tanh", "th.nn.ReLU"
        except Exception:
            resolved = getattr(th.nn, activation, None)  # "Tanh"
        if not (isinstance(resolved, type) and issubclass(resolved, th.nn.Module)):
            raise ValueError(
                f"policy_kwargs.activation_fn must name a torch.nn module such as nn.Tanh, got {activation!r}"
            )
        kwargs["activation_fn"] = resolved
    return kwargs


def default_callbacks() -> list[BaseCallback]:
    return [RewardTermsCallback()]


def evaluate(
    model: Any,
    env_id: str = "KukaReach-v0",
    n_episodes: int = 100,
    seed: int = 10_000,
    env_kwargs: dict[str, Any] | None = None,
    batch: int = 8,
    hold_time: float | None = None,
    hold_radius: float | None = None,
    keep_episodes: bool = False,
) -> dict[str, Any]:
    """Deterministic test episodes (the paper's "test rounds") on the native env.

    Episode ``i`` starts from ``reset(seed=seed + i)``; up to ``batch`` episodes run side by side so that
    the policy is queried once per step for all of them.

    :param model: anything with SB3's ``predict(observation, deterministic=True)`` (a model that trained on
        normalised observations gets them normalised: :func:`act`)
    :param hold_time: also report whether each episode ends with the end effector within ``hold_radius`` for this
        many seconds (meaningful on an env that runs on after the target is reached: ``end_on_success=False``)
    :param hold_radius: the radius of ``hold_time`` and of the time to reach, in metres (default: the env's
        success radius)
    :param keep_episodes: also return each episode's arm figures, in episode order, under ``"per_episode"``
        (``hold_distance``: the farthest the end effector strayed over the last ``hold_time``; ``distance``: the true
        distance to the target after each step, in metres)
    :return: mean and std of the native return and the mean episode length; where the env reports them, the
        success rate with a Wilson 95 % interval (``info["is_success"]``) and the mean final distance
        (``info["distance"]`` or the goals of a ``Dict`` observation); on this package's reach envs, the control
        period in s and the figures of :func:`sb3_hybrid_ddpg.evaluation.summarise` (error in mm, time to reach, hold
        rate, path, smoothness, limits)
    """
    from .evaluation import Arm, Trace, episode_figures, summarise

    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes must be an integer >= 1, got {n_episodes!r}")
    for name, value in (("hold_time", hold_time), ("hold_radius", hold_radius)):
        if value is not None and not (_is_number(value, 0, float("inf"), low_open=True) and math.isfinite(value)):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    with quiet_output(stderr=False):
        envs = [gym.make(env_id, **(env_kwargs or {})) for _ in range(max(1, min(batch, n_episodes)))]
    arm = Arm.of(envs[0], hold_radius)
    traces: dict[int, tuple[Trace, np.ndarray]] = {}
    figures: list[dict[str, Any]] = []
    successes: list[bool] = []
    returns, lengths, distances = [], [], []
    # slot -> (episode index, observation, length so far, return so far); episodes go to slots as they free up.
    slots: dict[int, tuple[int, Any, int, float]] = {}
    next_episode = 0
    try:
        while slots or next_episode < n_episodes:
            for slot, env in enumerate(envs):
                if slot not in slots and next_episode < n_episodes:
                    first, start = env.reset(seed=seed + next_episode)
                    slots[slot] = (next_episode, first, 0, 0.0)
                    if arm is not None:
                        traces[slot] = (Trace(), np.asarray(start["ee_position"], dtype=float))
                    next_episode += 1
            order = sorted(slots)
            actions = act(model, _stack([slots[slot][1] for slot in order]))
            for slot, action in zip(order, actions, strict=True):
                episode, _, length, total = slots[slot]
                obs, reward, terminated, truncated, info = envs[slot].step(action)
                slots[slot] = (episode, obs, length + 1, total + float(reward))
                if arm is not None:
                    traces[slot][0].add(info, action)
                if terminated or truncated:
                    del slots[slot]
                    if arm is not None:
                        trace, start_ee = traces.pop(slot)
                        figures.append({"episode": episode, **episode_figures(trace, arm, start_ee, hold_time)})
                    returns.append(total + float(reward))
                    lengths.append(length + 1)
                    if "is_success" in info:
                        successes.append(bool(info["is_success"]))
                    distance = _final_distance(obs, info)
                    if distance is not None:
                        distances.append(distance)
    finally:  # an interrupt too: no env left for the interpreter's exit to tear down
        for env in envs:
            env.close()
    result: dict[str, Any] = {
        "episodes": n_episodes,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "mean_episode_length": float(np.mean(lengths)),
    }
    if len(successes) == n_episodes:
        low, high = wilson_interval(int(np.sum(successes)), n_episodes)
        result.update(success_rate=float(np.mean(successes)), success_ci_low=low, success_ci_high=high)
    if len(distances) == n_episodes:
        result["mean_final_distance"] = float(np.mean(distances))
    if arm is not None:
        result.update(control_period_s=arm.control_period, **summarise(figures, hold_time, arm.radius))
        if keep_episodes:
            result["per_episode"] = sorted(figures, key=lambda e: e["episode"])
    elif hold_time is not None:
        raise ValueError(f"hold_time needs one of this package's reach envs (their true state), not {env_id}")
    return result


def record_gif(
    model: Any,
    env_id: str,
    path: str | Path,
    n_episodes: int = 4,
    max_episode_steps: int = 200,
    frame_every: int = 2,
    seed: int = 10_000,
    env_kwargs: dict[str, Any] | None = None,
) -> int:
    """Write a GIF of ``n_episodes`` whole deterministic test episodes (seeds ``seed + i``, as :func:`evaluate`).

    Every ``frame_every``-th step is a frame, played at the env's ``render_fps / frame_every``: real time.

    :return: the number of frames in the written GIF
    """
    from PIL import Image

    env = gym.make(env_id, render_mode="rgb_array", max_episode_steps=max_episode_steps, **(env_kwargs or {}))
    frames = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        frames.append(env.render())
        for step in itertools.count(1):
            obs, _, terminated, truncated, _ = env.step(act(model, obs))
            if terminated or truncated or step % frame_every == 0:
                frames.append(env.render())
            if terminated or truncated:
                frames.extend([frames[-1]] * 8)  # a short pause between episodes
                break
    fps = env.metadata.get("render_fps", 30) / frame_every
    env.close()
    images = [Image.fromarray(frame) for frame in frames]  # type: ignore[arg-type]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    with Image.open(path) as written:  # read back: the GIF writer merges identical consecutive frames
        return int(getattr(written, "n_frames", 1))


def _final_distance(obs: Any, info: dict[str, Any]) -> float | None:
    if "distance" in info:
        return float(info["distance"])
    if isinstance(obs, dict) and "achieved_goal" in obs and "desired_goal" in obs:
        return float(goal_distance(obs["achieved_goal"], obs["desired_goal"]))
    return None


def _stack(observations: list[Any]) -> Any:
    """A batch of observations, flat or ``Dict``, as ``model.predict`` takes it."""
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def save_json(path: Path, data: Any) -> None:
    """Write strict JSON (no NaN or infinity) atomically: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    os.replace(partial, path)


def _schedule(name: str, value: str) -> LinearSchedule:
    """rl-zoo3's schedule strings: ``lin_<x>`` decays linearly from x to 0 over the call to ``learn``."""
    kind, _, start = value.partition("_")
    try:
        if kind != "lin" or not 0 < float(start) <= 1:
            raise ValueError(kind)
        return LinearSchedule(float(start), 0.0, 1.0)
    except ValueError:
        raise ValueError(
            f"{name} must be a number or rl-zoo3's 'lin_<initial value>' in (0, 1], got {value!r}"
        ) from None


def zoo_dict(value: dict[str, Any] | str | None) -> dict[str, Any]:
    """An rl-zoo3 kwargs entry: a dict, or a string such as "dict(n_sampled_goal=4)" (which may name ``nn``)."""
    if isinstance(value, str):
        try:
            value = eval(value, {"__builtins__": {}, **_ZOO_NAMES})
        except Exception as error:
            raise ValueError(f"{value!r} is not rl-zoo3's dict(...) form ({type(error).__name__}: {error})") from None
    if not isinstance(value, dict | None):
        raise ValueError(f'expected a dict or rl-zoo3\'s "dict(...)" string, got {value!r}')
    return dict(value or {})


def _variant(name: str) -> dict[str, Any]:
    if name not in VARIANTS:
        raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {name!r}")
    return VARIANTS[name]


__all__ = [
    "ALGOS",
    "VARIANTS",
    "build_model",
    "default_callbacks",
    "evaluate",
    "load_hyperparams",
    "make_env",
    "reward_kwargs_of",
    "wilson_interval",
]
