"""SB3 callbacks of sb3-hybrid-ddpg."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any, ClassVar

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from .evaluation import evaluate
from .wrappers import TERM_NAMES


class StopAtStep(BaseCallback):
    """Raise a stop signal's exception at a safe point, not wherever the signal fell.

    A ``KeyboardInterrupt`` raised by a signal handler lands inside whatever the process was doing: a TensorBoard
    write (its writer thread and queue), an Optuna storage transaction, a trial being asked for, a checkpoint's zip.
    Within ``with StopAtStep():`` a handler calls :meth:`hand_over` instead of raising, and the stop is raised by
    :meth:`check`: at the next env step of a model that trains with this callback, or where the code that opened the
    block checks (between two tuning trials, after the last step).
    """

    _depth: ClassVar[int] = 0
    _pending: ClassVar[BaseException | None] = None

    def __enter__(self) -> StopAtStep:
        StopAtStep._depth += 1
        return self

    def __exit__(self, *exc_info: object) -> None:
        StopAtStep._depth -= 1
        if StopAtStep._depth == 0:
            StopAtStep._pending = None

    @classmethod
    def hand_over(cls, stop: BaseException) -> bool:
        """Keep ``stop`` for the next :meth:`check`; False outside every ``with StopAtStep()`` block."""
        if cls._depth == 0:
            return False
        cls._pending = stop
        return True

    @classmethod
    def pending(cls) -> bool:
        """Whether a stop was handed over and not raised yet."""
        return cls._pending is not None

    @classmethod
    def check(cls) -> None:
        """Raise the stop handed over, if any."""
        if cls._pending is not None:
            stop, cls._pending = cls._pending, None
            raise stop

    def _on_step(self) -> bool:
        self.check()
        return True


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


class PeriodicEvaluation(BaseCallback):
    """Deterministic test episodes every ``eval_every`` env steps, as :func:`~sb3_hybrid_ddpg.evaluation.evaluate`
    runs them, each result handed to :meth:`on_result`; the seconds spent testing are kept apart from training's.
    The benchmarks' learning curves and the tuning trials' reports are this callback.

    :param env_id: the env tested (built for each test, as ``evaluate`` builds it)
    :param eval_every: env steps between two tests
    :param n_episodes: test episodes per test
    :param env_kwargs: keywords of the test env (its step limit, a success radius)
    :param checkpoints: env steps also tested, with ``checkpoint_episodes`` episodes
    :param checkpoint_episodes: test episodes at the checkpoints (default: ``n_episodes``)
    """

    def __init__(
        self,
        env_id: str,
        eval_every: int,
        n_episodes: int,
        env_kwargs: dict[str, Any] | None = None,
        checkpoints: Iterable[int] = (),
        checkpoint_episodes: int | None = None,
    ) -> None:
        super().__init__()
        self.env_id, self.eval_every, self.n_episodes = env_id, eval_every, n_episodes
        self.env_kwargs = dict(env_kwargs or {})
        self.checkpoints = list(checkpoints)
        self.checkpoint_episodes = checkpoint_episodes or n_episodes
        #: The latest test's result, and the seconds all tests took.
        self.last: dict[str, float] = {}
        self.evaluating_s = 0.0

    def is_test_step(self, steps: int) -> bool:
        return steps % self.eval_every == 0 or steps in self.checkpoints

    def _on_step(self) -> bool:
        if self.is_test_step(self.num_timesteps):
            self.test()
        return True

    def test(self) -> dict[str, float]:
        """Test the model now; hand the result to :meth:`on_result` and return it."""
        begin = time.perf_counter()
        steps = self.num_timesteps
        n = self.checkpoint_episodes if steps in self.checkpoints else self.n_episodes
        self.last = evaluate(self.model, self.env_id, n_episodes=n, env_kwargs=self.env_kwargs)
        self.evaluating_s += time.perf_counter() - begin
        self.on_result(steps, self.last)
        return self.last

    def on_result(self, steps: int, result: dict[str, float]) -> None:
        """Called with each test's result (a subclass records or reports it)."""


class PrioritizedReplay(BaseCallback):
    """Makes the model it is given to :func:`prioritized` when ``learn`` starts: the route for rl-zoo3, whose
    ``--algo ddpg`` builds SB3's own class. In the entry: ``callback: sb3_hybrid_ddpg.prioritized.PrioritizedReplay``
    beside ``replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.prioritized').PrioritizedReplayBuffer``.
    The model's class becomes ``prioritized(type(model))``; what it saves is unchanged.
    """

    def _init_callback(self) -> None:
        from .prioritized import prioritized  # the buffers' module imports this one

        if not getattr(self.model, "updates_priorities", False):
            self.model.__class__ = prioritized(type(self.model))

    def _on_step(self) -> bool:
        return True
