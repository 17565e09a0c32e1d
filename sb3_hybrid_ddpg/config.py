"""The vocabulary of a run: algorithms, variants, the rl-zoo3 entry and every check of its values."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from importlib import resources
from typing import Any

import gymnasium as gym
import torch as th
import yaml
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecNormalize

ALGOS: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}

#: What trains the algorithms: SB3 (PyTorch) or SBX (Stable Baselines Jax: SB3's API and replay buffers, its losses in
#: JAX; the ``sbx`` extra). docs/sbx.md says which parts work with which.
BACKENDS = ("sb3", "sbx")


def algorithms(backend: str = "sb3") -> dict[str, type[OffPolicyAlgorithm]]:
    """The classes of :data:`ALGOS` in ``backend``."""
    if backend == "sb3":
        return ALGOS
    if backend != "sbx":
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    try:
        import sbx
    except ImportError:
        raise ValueError("backend sbx needs SBX: pip install 'sb3-hybrid-ddpg[sbx]'") from None
    return {"ddpg": sbx.DDPG, "td3": sbx.TD3, "sac": sbx.SAC}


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


def variant_spec(name: str) -> dict[str, Any]:
    if name not in VARIANTS:
        raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {name!r}")
    return VARIANTS[name]


#: The variant the measurements support as default (docs/benchmarks.md): the ranked buffer on the native reward.
DEFAULT_VARIANT = "ranked"


def variant_of(reward: str | None = None, buffer: str | None = None, variant: str | None = None) -> str:
    """The variant named by its axes, the others as in ``variant`` (default :data:`DEFAULT_VARIANT`); refused if
    they disagree."""
    base = variant_spec(variant or DEFAULT_VARIANT)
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
ZOO_ONLY_KEYS = {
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


def shaping_kwargs(algo: str, hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The ``HybridRewardWrapper`` kwargs a run trains with: the entry's, the potential shaping discounting with the
    algorithm's ``gamma`` (the entry's, else the algorithm's default) unless the entry's wrapper sets its own."""
    default = inspect.signature(ALGOS[algo].__init__).parameters["gamma"].default
    return {"gamma": hyperparams.get("gamma", default), **reward_kwargs_of(hyperparams)}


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


def is_number(value: Any, low: float, high: float, low_open: bool = False) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    return (low < value if low_open else low <= value) and value <= high


#: key -> (check, what it must be): values SB3 would take without a word and then learn nothing from, or fail on
#: deep inside training (after the run folder was made). Keys left out are SB3's own to check.
_VALUE_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "gamma": (lambda v: is_number(v, 0, 1, low_open=True), "in (0, 1]"),
    # 0 learns nothing; above 1 Adam diverges at once (1e10: NaN actions within a few steps).
    "learning_rate": (
        lambda v: isinstance(v, str) or is_number(v, 0, 1, low_open=True),
        "a number in (0, 1] or rl-zoo3's 'lin_<initial value>'",
    ),
    "tau": (lambda v: is_number(v, 0, 1, low_open=True), "in (0, 1]"),
    "batch_size": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "buffer_size": (lambda v: _is_int(v, 1), "an integer >= 1"),
    "learning_starts": (lambda v: _is_int(v, 0), "an integer >= 0"),
    "train_freq": (_is_train_freq, 'an integer >= 1 or [n, "step" | "episode"]'),
    "gradient_steps": (lambda v: v == -1 or _is_int(v, 1), "an integer >= 1, or -1 (as many as env steps)"),
    "noise_type": (lambda v: v is None or v in NOISES, f"one of {', '.join(map(repr, NOISES))} or null"),
    "noise_std": (lambda v: is_number(v, 0, float("inf")), "a number >= 0"),
    "policy_kwargs": (_has_layer_sizes, "a dict whose net_arch is a list of layer sizes (or a dict of them)"),
}


def check_values(hyperparams: dict[str, Any]) -> None:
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


def schedule(name: str, value: str) -> LinearSchedule:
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
