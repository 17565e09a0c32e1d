"""The algorithms' side of :mod:`sb3_hybrid_ddpg.prioritized`: while a prioritized batch is out, the critic loss an
algorithm's module calls is weighted per sample by the batch's importance weights (LAP: the Huber loss), each sample's
TD error is recorded, and the new priorities go back to the buffer after the gradient step."""

from __future__ import annotations

import functools
import importlib
import threading
from collections.abc import Callable
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from torch.nn import functional

if TYPE_CHECKING:
    from .priority_tree import _Prioritized


class PrioritizedReplayBufferSamples(ReplayBufferSamples):
    """SB3's ``ReplayBufferSamples`` (so that code which checks for them takes these) with each sample's importance
    weight, ``weights`` of shape ``(batch, 1)``, and flat index ``row * n_envs + env``, ``indices``."""

    weights: th.Tensor
    indices: np.ndarray


class PrioritizedDictReplayBufferSamples(DictReplayBufferSamples):
    """SB3's ``DictReplayBufferSamples`` with ``weights`` and ``indices`` (:class:`PrioritizedReplayBufferSamples`)."""

    weights: th.Tensor
    indices: np.ndarray


Samples = PrioritizedReplayBufferSamples | PrioritizedDictReplayBufferSamples


STATE = threading.local()  # the buffer of the prioritized train() running on this thread, and its batch out


class Batch:
    """A batch out of a prioritized buffer: its weights, and the largest |TD error| of each sample over the loss
    calls (the critics) it met."""

    def __init__(self, samples: Samples) -> None:
        self.weights, self.indices = samples.weights, samples.indices
        self.td_errors: th.Tensor | None = None

    def record(self, td_errors: th.Tensor) -> None:
        td_errors = td_errors.detach().reshape(len(self.indices), -1).abs().amax(dim=1)
        self.td_errors = td_errors if self.td_errors is None else th.maximum(self.td_errors, td_errors)


def batch_out(buffer: _Prioritized, samples: Samples) -> None:
    if getattr(STATE, "buffer", None) is buffer:
        write_back()
        STATE.batch = Batch(samples)


def write_back() -> None:
    """The new priorities of the batch out (its TD errors), or the refusal of a train() that never met the loss."""
    batch = getattr(STATE, "batch", None)
    if batch is None:
        return
    STATE.batch = None
    if batch.td_errors is None:
        raise RuntimeError(
            "prioritized replay: the algorithm's train() sampled a batch but computed no loss through the function "
            f"this package weights ({', '.join(sorted(set(LOSSES.values())))}): this release of it is not supported"
        )
    STATE.buffer.update_priorities(batch.indices, batch.td_errors.cpu().numpy())


def weighted(elementwise: Callable[..., th.Tensor], huber: Callable[..., th.Tensor] | None = None) -> Callable:
    """``elementwise(input, target, reduction=...)``'s mean weighted per sample by the batch out's importance weights,
    recording each sample's TD error (``huber`` replaces it under LAP); the function itself with no batch out."""

    @functools.wraps(elementwise)
    def loss(input: th.Tensor, target: th.Tensor, *args: Any, **kwargs: Any) -> th.Tensor:
        batch = getattr(STATE, "batch", None)
        if batch is None or args or kwargs or len(input) != len(batch.indices):
            return elementwise(input, target, *args, **kwargs)
        batch.record(target - input)
        if STATE.buffer.loss_adjusted:
            return (huber or elementwise)(input, target)
        per_sample = elementwise(input, target, reduction="none").reshape(len(input), -1).mean(dim=1, keepdim=True)
        return (batch.weights * per_sample).mean()

    return loss


class WeightedFunctional(ModuleType):
    """``torch.nn.functional`` with the two critic losses SB3 uses weighted: installed as ``F`` in the algorithms'
    modules; every other name is torch's own."""

    def __init__(self) -> None:
        super().__init__("torch.nn.functional")
        self.mse_loss = weighted(functional.mse_loss, huber=functional.smooth_l1_loss)
        self.smooth_l1_loss = weighted(functional.smooth_l1_loss)

    def __getattr__(self, name: str) -> Any:
        return getattr(functional, name)


def quantile_huber_per_sample(current: th.Tensor, target: th.Tensor) -> th.Tensor:
    """sb3-contrib's ``quantile_huber_loss`` in TQC's form (critics x quantiles against target quantiles), kept per
    sample: the mean over all but the batch dimension."""
    n_quantiles = current.shape[-1]
    cum_prob = ((th.arange(n_quantiles, device=current.device, dtype=th.float) + 0.5) / n_quantiles).view(1, 1, -1, 1)
    delta = target.unsqueeze(-2) - current.unsqueeze(-1)
    huber = th.where(delta.abs() > 1, delta.abs() - 0.5, delta**2 * 0.5)
    return (th.abs(cum_prob - (delta.detach() < 0).float()) * huber).reshape(len(current), -1).mean(dim=1)


def tqc_loss(current: th.Tensor, target: th.Tensor, sum_over_quantiles: bool = True, **kwargs: Any) -> th.Tensor:
    """TQC's ``quantile_huber_loss``, weighted per sample while a prioritized batch is out."""
    from sb3_contrib.common.utils import quantile_huber_loss

    batch = getattr(STATE, "batch", None)
    if batch is None or sum_over_quantiles or kwargs or current.ndim != 3 or len(current) != len(batch.indices):
        return quantile_huber_loss(current, target, sum_over_quantiles=sum_over_quantiles, **kwargs)
    # The TD error of the mean: the target's mean quantile against the mean of the critics' quantiles.
    batch.record(target.mean(dim=-1) - current.mean(dim=(-2, -1)))
    if STATE.buffer.loss_adjusted:  # the quantile loss is already a Huber loss: LAP leaves it unweighted
        return quantile_huber_loss(current, target, sum_over_quantiles=False)
    return (batch.weights.reshape(-1) * quantile_huber_per_sample(current, target)).mean()


#: The module of each supported algorithm's ``train()`` and the name of the loss it calls there.
LOSSES = {
    "stable_baselines3.td3.td3": "F.mse_loss",  # DDPG and TD3
    "stable_baselines3.sac.sac": "F.mse_loss",
    "stable_baselines3.dqn.dqn": "F.smooth_l1_loss",
    "sb3_contrib.crossq.crossq": "F.mse_loss",
    "sb3_contrib.tqc.tqc": "quantile_huber_loss",
}


def install(module_name: str) -> None:
    """Put the weighted loss into ``module_name`` once (it is the stock loss whenever no prioritized batch is out)."""
    module = importlib.import_module(module_name)
    if LOSSES[module_name] == "quantile_huber_loss":
        module.quantile_huber_loss = tqc_loss  # type: ignore[attr-defined]
    elif not isinstance(module.F, WeightedFunctional):
        module.F = WeightedFunctional()  # type: ignore[attr-defined]
