"""Run an rl-zoo3 script with this package's env ids registered.

    python -m sb3_hybrid_ddpg.zoo record_video --algo ddpg --env KukaReach-v0 -f logs -n 300
    python -m sb3_hybrid_ddpg.zoo tune_reward --algo ddpg --env KukaReach-v0 -optimize --n-trials 50 ...
    python -m sb3_hybrid_ddpg.zoo plot_train --output curve.png --algo ddpg --env KukaReach-v0 -f logs

``rl_zoo3.train`` and ``rl_zoo3.enjoy`` take ``--gym-packages sb3_hybrid_ddpg``, but ``rl_zoo3.record_video``
and ``rl_zoo3.record_training`` have no such option and look the id up before importing anything of ours.
``plot_train`` is ``rl_zoo3.plots.plot_train`` writing ``--output``: rl-zoo3's only calls ``plt.show()``, which
on a headless machine shows nothing and exits 0. ``tune_reward`` is ``rl_zoo3.train`` whose ``-optimize`` also
samples the reward constants (see :class:`RewardTuningExperimentManager`).
"""

from __future__ import annotations

import functools
import runpy
import sys
from typing import Any

try:
    import rl_zoo3.train
    from rl_zoo3 import exp_manager
    from rl_zoo3.exp_manager import ExperimentManager
except ImportError as error:  # a command-line module: one line naming the extra, exit 2, as the main command does
    print(f"sb3_hybrid_ddpg.zoo needs rl-zoo3 ({error}): pip install 'sb3-hybrid-ddpg[zoo]'", file=sys.stderr)
    raise SystemExit(2) from None

import sb3_hybrid_ddpg  # noqa: F401  (registers KukaReach-v0 and KukaReachGoal-v0)

from .trials import sample_reward_params
from .wrappers import HybridRewardWrapper

SCRIPTS = ("train", "enjoy", "record_video", "record_training", "tune_reward", "plot_train")


class RewardTuningExperimentManager(ExperimentManager):
    """rl-zoo3's ``ExperimentManager`` whose ``-optimize`` trials also sample ``HybridRewardWrapper``'s constants.

    rl-zoo3 has no sampler hook for env-wrapper kwargs. Each trial trains on the env wrapped in
    ``HybridRewardWrapper(zone_shaping="potential", gamma=<the trial's gamma>, **sampled)``, with the
    constants of :func:`sb3_hybrid_ddpg.trials.sample_reward_params` next to rl-zoo3's own
    hyperparameters in the trial; the shaping discounts with the gamma the trial's algorithm uses (rl-zoo3's
    sampled one, else the entry's), so it stays policy-invariant. Its evaluation env is the native one (no
    ``env_wrapper``), so every trial is scored on the same reward, whatever constants it trained with.
    """

    _trial_wrapper: Any = None

    def objective(self, trial: Any) -> float:
        constants = sample_reward_params(trial)
        # rl-zoo3 samples its hyperparameters (gamma among them) inside objective: record what its sampler returns.
        sampler = exp_manager.HYPERPARAMS_SAMPLER[self.algo]
        self._sampled: dict[str, Any] = {}

        def recording(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
            self._sampled = sampler(trial, n_actions, n_envs, additional_args)
            return self._sampled

        exp_manager.HYPERPARAMS_SAMPLER[self.algo] = recording
        self._trial_wrapper = functools.partial(HybridRewardWrapper, zone_shaping="potential", **constants)
        try:
            return float(super().objective(trial))
        finally:
            exp_manager.HYPERPARAMS_SAMPLER[self.algo] = sampler

    def shaping_gamma(self) -> float:
        """The discount of the trial's algorithm: rl-zoo3's sampled gamma, else the entry's (SB3's 0.99 default)."""
        return float(self._sampled.get("gamma", self._hyperparams.get("gamma", 0.99)))

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> Any:
        if self._trial_wrapper is None:  # not optimising: the entry's own wrappers
            return super().create_envs(n_envs, eval_env, no_log)
        wrapper = functools.partial(self._trial_wrapper, gamma=self.shaping_gamma())
        entry_wrapper, self.env_wrapper = self.env_wrapper, None if eval_env else wrapper
        try:
            return super().create_envs(n_envs, eval_env, no_log)
        finally:
            self.env_wrapper = entry_wrapper


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in SCRIPTS:
        raise SystemExit(f"usage: python -m sb3_hybrid_ddpg.zoo {{{','.join(SCRIPTS)}}} [rl-zoo3 arguments]")
    script = sys.argv.pop(1)
    if script == "tune_reward":
        sys.argv[0] = "rl_zoo3.train"
        rl_zoo3.train.ExperimentManager = RewardTuningExperimentManager  # type: ignore[misc]
        rl_zoo3.train.train()
        return
    if script == "plot_train":
        _plot_train()
        return
    module = f"rl_zoo3.{script}"
    sys.argv[0] = module
    runpy.run_module(module, run_name="__main__", alter_sys=True)


def _plot_train() -> None:
    """rl-zoo3's ``plots.plot_train``, which only calls ``plt.show()``, writing ``--output`` instead (headless)."""
    if "--output" not in sys.argv[:-1]:
        raise SystemExit("usage: python -m sb3_hybrid_ddpg.zoo plot_train --output FILE.png [plot_train arguments]")
    at = sys.argv.index("--output")
    output = sys.argv[at + 1]
    del sys.argv[at : at + 2]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.show = lambda *args, **kwargs: plt.savefig(output, dpi=120, bbox_inches="tight")
    sys.argv[0] = "rl_zoo3.plots.plot_train"
    runpy.run_module("rl_zoo3.plots.plot_train", run_name="__main__", alter_sys=True)
    print(f"wrote {output}")


if __name__ == "__main__":
    main()
