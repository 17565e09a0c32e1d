"""The tasks and methods of the cross-task study (cross_task.py runs them, generalization.py reports them): one
registry that both import, so neither imports the other."""

from __future__ import annotations

import hashlib
import inspect
from typing import Any

import yaml

from sb3_hybrid_ddpg.buffers import RewardRankedReplayBuffer
from sb3_hybrid_ddpg.config import VARIANTS
from sb3_hybrid_ddpg.her import EpisodeRankedHerReplayBuffer
from sb3_hybrid_ddpg.prioritized import PrioritizedHerReplayBuffer
from sb3_hybrid_ddpg.ranking import own_constants
from sb3_hybrid_ddpg.success_terminal import SuccessTerminalHerReplayBuffer
from sb3_hybrid_ddpg.wrappers import HybridRewardWrapper

#: Hyperparameters for the goal-conditioned reach tasks. rl-zoo3 has none for DDPG or TD3 there; these are its
#: TQC entries for PandaReach-v1 and FetchReach-v1 (gamma, learning rate, batch, learning_starts, [64, 64], HER's
#: "future" with 4 goals) with our choices: Gaussian action noise 0.1 (rl-zoo3's DDPG/TD3 value for Pendulum-v1),
#: a 100k buffer (rl-zoo3: 1M; either holds every transition of these budgets) and no observation normalisation
#: (rl-zoo3 normalises for TQC; the parts under test do not depend on it).
GOAL_HYPERPARAMS: dict[str, Any] = {
    "policy": "MultiInputPolicy",
    "gamma": 0.95,
    "learning_rate": 0.001,
    "batch_size": 256,
    "buffer_size": 100_000,
    "learning_starts": 1000,
    "train_freq": 1,
    "gradient_steps": 1,
    "noise_type": "normal",
    "noise_std": 0.1,
    "policy_kwargs": {"net_arch": [64, 64]},
    "replay_buffer_kwargs": {"goal_selection_strategy": "future", "n_sampled_goal": 4},
}
_GOAL = {"timesteps": 5000, "eval_every": 1000, "eval_episodes": 20, "final_episodes": 100, "metric": "success_rate"}
#: task (its env id) -> packages that register it, its reward, whether it is goal-conditioned, whether the hybrid
#: reward runs on it, budget and test schedule, the
#: metric and the threshold that "env steps and wall-clock to" refer to.
TASKS: dict[str, dict[str, Any]] = {
    "PandaReach-v3": {
        "packages": ["panda_gym"],
        "reward": "sparse",
        "goal": True,
        "hybrid": True,
        **_GOAL,
        "threshold": 0.9,
        # Why the hybrid reward fails with HER: its terms one at a time (3 seeds), on this task only.
        "probes": ["ddpg_her_r1_safe", "ddpg_her_r1_sparse_safe", "ddpg_her_r1_zone_safe", "ddpg_her_hybrid_tuned"],
    },
    # rl-zoo3's 20k steps (its TQC entry): at 5k every method but one DDPG + HER seed stayed at 0 % (seeds 0-1,
    # results/cross_task_fetch5k).
    "FetchReach-v4": {
        "packages": ["gymnasium_robotics"],
        "reward": "sparse",
        "goal": True,
        "hybrid": True,
        **_GOAL,
        "timesteps": 20000,
        "eval_every": 2000,
        "threshold": 0.9,
        # Why the kuka-tuned hybrid reward with HER-safe success fails here but not on PandaReach-v3: on SB3's own
        # HER (this env never ends an episode at success), and the distance term alone.
        "probes": ["ddpg_her_r1_safe", "ddpg_her_hybrid_tuned", "td3_her_hybrid_tuned_safe"],
    },
    # This project's own goal reach at its standard 5 cm radius, a non-regression row of issue #23 for episode-ranked
    # HER (the precise reach below is the same env at 1.5 cm): 200-step episodes, the native dense -d reward, success
    # ends an episode. Budget 20k, above what the ablation's DDPG + HER took to 95 % on this env (docs/benchmarks.md,
    # "Ablation (ablation)").
    "KukaReachGoal-v0": {
        "env_kwargs": {"max_episode_steps": 200},
        "packages": [],
        "reward": "dense",
        "goal": True,
        "hybrid": False,
        **_GOAL,
        "timesteps": 20000,
        "eval_every": 2000,
        "eval_episodes": 50,
        "threshold": 0.9,
        "methods": ["ddpg_her", "ddpg_her_ranked", "td3_her", "td3_her_ranked"],
    },
    # The hybrid reward replaces the env's reward, so on the dense twin it would repeat PandaReach-v3's runs.
    "PandaReachDense-v3": {
        "packages": ["panda_gym"],
        "reward": "dense",
        "goal": True,
        "hybrid": False,
        **_GOAL,
        "threshold": 0.9,
    },
    # The paper's future work, a harder arm task (issue #23): sparse pushing, learned with HER. [256, 256] as in the
    # probe that filed the issue. The budget comes from the pilot (results/push_pilot: stock DDPG + HER, 200k steps,
    # tested every 10k): 100k, where its median test success lies inside 10-70 % (docs/generalization.md). The hybrid
    # reward's form is the one that met issue #23's HER-safe goal on PandaReach-v3, which also ends an episode at
    # success (the paper's and the potential shaping's collapsed there).
    "PandaPush-v3": {
        "packages": ["panda_gym"],
        "reward": "sparse",
        "goal": True,
        "hybrid": True,
        **_GOAL,
        "timesteps": 100000,
        "eval_every": 10000,
        "eval_episodes": 50,
        "threshold": 0.5,
        "hyperparams": {"buffer_size": 1_000_000, "policy_kwargs": {"net_arch": [256, 256]}},
        "methods": ["ddpg_her", "ddpg_her_ranked", "td3_her", "td3_her_ranked", "ddpg_her_hybrid_tuned_safe"],
    },
    # A precise reach (issue #23): KukaReachGoal-v0 with a 1.5 cm success radius (its default: 5 cm) and 200-step
    # episodes; the native dense -d reward, success ends an episode. Budget 50k, from the pilot (results/precise_pilot,
    # docs/generalization.md): stock HER's median test success lies inside 10-70 % over most of it, and most seeds
    # reach the 90 % threshold within it, so env steps to 90 % are measurable.
    "KukaReachPrecise": {
        "env_id": "KukaReachGoal-v0",
        "env_kwargs": {"distance_threshold": 0.015, "max_episode_steps": 200},
        "packages": [],
        "reward": "dense",
        "goal": True,
        "hybrid": False,
        **_GOAL,
        "timesteps": 50000,
        "eval_every": 2500,
        "eval_episodes": 50,
        "threshold": 0.9,
        "methods": ["ddpg_her", "ddpg_her_ranked", "td3_her", "td3_her_ranked", "ddpg_her_safe"],
    },
    # rl-zoo3's own DDPG and TD3 entries (20k steps, 10k of them random); -200 is a common "solved" return.
    "Pendulum-v1": {
        "packages": [],
        "reward": "dense",
        "goal": False,
        "hybrid": False,
        "timesteps": 20000,
        "eval_every": 2000,
        "eval_episodes": 10,
        "final_episodes": 50,
        "metric": "mean_return",
        "threshold": -200.0,
    },
}
#: The one method registry: method -> (algo, variant, her), a method being algorithm x reward x buffer (the
#: variant, sb3_hybrid_ddpg.config.VARIANTS) x HER; named ``<algo>[_her][_<variant>]`` ("ddpg", "td3_her_ranked",
#: "ddpg_hybrid_potential"). The task is the study's (cross_task.py: --tasks; ablation.py: KukaReach-v0, whose goal
#: form trains the HER methods, and its older names as aliases).
METHODS: dict[str, tuple[str, str, bool]] = {
    f"{algo}{'_her' * her}{'' if variant == 'original' else '_' + variant}": (algo, variant, her)
    for algo in ("ddpg", "td3", "sac")
    for her in (False, True)
    for variant in VARIANTS
}
# Issue #23: the HER-safe success (terminate_on_success) on the native and the hybrid rewards.
METHODS.update(
    ddpg_her_safe=("ddpg", "original", True),
    ddpg_her_hybrid_safe=("ddpg", "hybrid", True),
    ddpg_her_hybrid_potential_safe=("ddpg", "hybrid_potential", True),
)
#: The probe of why the hybrid reward fails with HER (issue #23): the potential shaping with HER-safe success,
#: one term set or constant set each. method -> HybridRewardWrapper kwargs.
REWARD_PROBES: dict[str, dict[str, Any]] = {
    "ddpg_her_r1_safe": {"use_sparse": False, "use_direction": False, "use_zone": False},
    "ddpg_her_r1_sparse_safe": {"use_direction": False, "use_zone": False},
    "ddpg_her_r1_zone_safe": {"use_sparse": False, "use_direction": False},
    "ddpg_her_hybrid_tuned_safe": {"preset": "kuka-tuned"},
    "ddpg_her_hybrid_tuned": {"preset": "kuka-tuned"},  # the same without the HER-safe success
}
METHODS.update({name: ("ddpg", "hybrid_potential", True) for name in REWARD_PROBES})
# The same with TD3, whose twin critics and target smoothing damp the overestimation DDPG's saturated actors show
# on FetchReach-v4 (docs/reward.md).
REWARD_PROBES["td3_her_hybrid_tuned_safe"] = REWARD_PROBES["ddpg_her_hybrid_tuned_safe"]
METHODS["td3_her_hybrid_tuned_safe"] = ("td3", "hybrid_potential", True)
#: The methods whose relabelled transitions that reach their goal are terminal.
SAFE = {name for name in METHODS if name.endswith("_safe")}
#: method -> the method it changes one part of: what "helped" or "hurt" is measured against.
BASELINES = {
    "ddpg_ranked": "ddpg",
    "td3_ranked": "td3",
    "ddpg_her": "ddpg",
    "td3_her": "td3",
    "ddpg_hybrid": "ddpg",
    "ddpg_hybrid_potential": "ddpg",
    "ddpg_her_hybrid": "ddpg_her",
    "ddpg_her_hybrid_potential": "ddpg_her",
    "ddpg_her_ranked": "ddpg_her",
    "td3_her_ranked": "td3_her",
    "ddpg_her_safe": "ddpg_her",
    "ddpg_her_hybrid_safe": "ddpg_her",
    "ddpg_her_hybrid_potential_safe": "ddpg_her",
    **{name: "ddpg_her" for name in REWARD_PROBES},
    "td3_her_hybrid_tuned_safe": "td3_her",
}
#: Overrides (``method:key=value``) that go to the replay buffer's kwargs: the package's buffers' constants (read
#: from their signatures) and HER's.
BUFFER_KEYS = {"n_sampled_goal", "goal_selection_strategy"}
BUFFER_KEYS |= {k for cls in (RewardRankedReplayBuffer, EpisodeRankedHerReplayBuffer, SuccessTerminalHerReplayBuffer,
                              PrioritizedHerReplayBuffer) for k in own_constants(cls)}  # fmt: skip
#: The studies' episode-ranked HER methods count their fractions in episodes, as every record made before the
#: buffer's default became ``"transitions"`` did (those records store no ``fractions_of``): a name keeps its meaning,
#: and ``<method>:fractions_of=transitions`` names the buffer's default.
RANKED_HER_PINNED = {"fractions_of": "episodes"}
#: Overrides that go to the hybrid reward (``ddpg_her_hybrid_tuned_safe:sparse_reward=1``; ``gamma`` is the
#: algorithm's and the potential shaping's); refused under the env's own reward, which has no constants.
REWARD_KEYS = set(inspect.signature(HybridRewardWrapper).parameters) - {"env", "zone_shaping"}
SEEDS = [0, 1, 2, 3, 4]
SMOKE = {"timesteps": 300, "eval_every": 100, "eval_episodes": 1, "final_episodes": 2, "learning_starts": 100}


def methods_of(task: str) -> list[str]:
    spec = TASKS[task]
    if "methods" in spec:
        return list(spec["methods"])
    names = ["ddpg", "ddpg_ranked", "td3", "td3_ranked"]
    if spec["goal"]:
        names += ["ddpg_her", "td3_her", "ddpg_her_ranked", "td3_her_ranked", "ddpg_her_safe"]
    if spec["hybrid"]:
        names += ["ddpg_hybrid", "ddpg_hybrid_potential", "ddpg_her_hybrid", "ddpg_her_hybrid_potential"]
        names += ["ddpg_her_hybrid_safe", "ddpg_her_hybrid_potential_safe", "ddpg_her_hybrid_tuned_safe"]
    return names + [name for name in REWARD_PROBES if name in spec.get("probes", ())]


def buffer_overrides(variant: str, her: bool, overrides: dict[str, Any]) -> dict[str, Any]:
    """Take a method's buffer overrides out of ``overrides``, over the studies' pinned constants where it is an
    episode-ranked HER method."""
    given = {k: overrides.pop(k) for k in list(overrides) if k in BUFFER_KEYS}
    return {**(RANKED_HER_PINNED if her and VARIANTS[variant]["buffer"] == "ranked" else {}), **given}


def refuse_unknown(methods: list[str], known: Any) -> None:
    """Refuse, in one line naming it, a method whose name is not in ``known``."""
    for method in methods:
        if split_method(method)[0] not in known:
            raise SystemExit(f"--methods: {method!r} is not one of {sorted(known)} (with optional :key=value,...)")


def refuse_reward_keys(method: str, variant: str, overrides: dict[str, Any]) -> None:
    """Refuse a method's reward constants where its variant trains on the env's own reward."""
    if VARIANTS[variant]["zone_shaping"] is None and (given := sorted(set(overrides) & REWARD_KEYS - {"gamma"})):
        raise SystemExit(f"--methods: {method!r} trains on the env's own reward, which takes no {', '.join(given)}")


def split_method(method: str) -> tuple[str, dict[str, Any]]:
    """``<method>`` or ``<method>:<key>=<value>,...``: the name and its overrides (buffer kwargs, hyperparameters,
    ``timesteps``), values read as YAML (``ranked:priority_weight=0.25``, ``ddpg_her:learning_rate=0.0003``);
    ``net_arch=64x64`` sets the policy's hidden layers; ``normalize=obs`` normalises the observations only (rl-zoo3's
    ``normalize: "{'norm_obs': True, 'norm_reward': False}"``)."""
    name, _, text = method.partition(":")
    overrides = {k: yaml.safe_load(v) for k, v in (item.split("=") for item in text.split(","))} if text else {}
    if "net_arch" in overrides:
        overrides["policy_kwargs"] = {"net_arch": [int(width) for width in str(overrides.pop("net_arch")).split("x")]}
    if overrides.get("normalize") == "obs":
        overrides["normalize"] = "{'norm_obs': True, 'norm_reward': False}"
    return name, overrides


def file_stem(method: str) -> str:
    """A method's record file name (without the seed): its name and overrides, or the name and a hash if too long."""
    stem = method.replace(":", "_").replace(",", "_").replace("=", "")
    if len(stem) > 100:  # a tuned trial's ten overrides: too long for a file name; the record keeps the method
        stem = f"{method.partition(':')[0]}_{hashlib.sha1(method.encode()).hexdigest()[:10]}"
    return stem
