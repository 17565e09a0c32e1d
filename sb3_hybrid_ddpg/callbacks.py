"""SB3 callbacks of sb3-hybrid-ddpg."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from .wrappers import TERM_NAMES


class RewardTermsCallback(BaseCallback):
    """Log the per-episode sum of each hybrid-reward term, their total and the success rate.

    Reads ``info["reward_terms"]`` written by :class:`~sb3_hybrid_ddpg.wrappers.HybridRewardWrapper` and
    records, at each episode end, ``reward_terms/<term>``, ``reward_terms/episode_return`` and
    ``reward_terms/success_rate`` as means over the logging interval (TensorBoard, CSV, stdout).
    Finished episodes are also kept in :attr:`episodes`.

    :param verbose: SB3 verbosity level
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self._sums: np.ndarray | None = None
        #: One dict per finished episode: the term sums, ``episode_return`` and ``is_success``.
        self.episodes: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        if self._sums is None:
            self._sums = np.zeros((len(infos), len(TERM_NAMES)))
        for env_index, (info, done) in enumerate(zip(infos, self.locals["dones"], strict=True)):
            if "reward_terms" not in info:
                continue
            self._sums[env_index] += [info["reward_terms"][name] for name in TERM_NAMES]
            if done:
                episode = dict(zip(TERM_NAMES, self._sums[env_index].tolist(), strict=True))
                episode["episode_return"] = float(self._sums[env_index].sum())
                episode["is_success"] = float(info.get("is_success", False))
                for key, value in episode.items():
                    name = "success_rate" if key == "is_success" else key
                    self.logger.record_mean(f"reward_terms/{name}", value)
                self.episodes.append(episode)
                self._sums[env_index] = 0.0
        return True
