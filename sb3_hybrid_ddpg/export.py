"""A trained actor outside Python's training stack: ONNX export, checked against SB3's own ``predict``.

``export_onnx(model, path)`` writes the deterministic actor of a DDPG, TD3 or SAC model (flat or ``Dict``
observations) as one ONNX graph that takes the observation exactly as the env gives it (a ``Dict`` observation as one
input per key, named after it) and returns the action exactly as ``model.predict(obs, deterministic=True)`` does: in
the env's action units (SB3's squashing to [-1, 1] and its rescaling to the action space's bounds are in the graph).
Where the run normalised its observations (rl-zoo3's ``vecnormalize.pkl`` beside the model), the normalisation is
folded in too. SB3's documentation shows the export; this module adds the check: :func:`check_parity` runs
onnxruntime and ``predict`` on the same observations (normalised first where the model holds the run's
``VecNormalize``, as ``evaluate`` loads it) and reports the largest difference.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from .evaluation import act


class OnnxActor(th.nn.Module):
    """The deterministic actor of ``model`` as SB3's ``predict`` applies it, from raw observations to env actions.

    :param model: a DDPG, TD3 or SAC model (its actor is what is exported)
    :param normalization: ``(mean, var, epsilon, clip)`` per observation key (``None`` for a flat observation's
        key), from a ``VecNormalize`` the run trained with; None: the observations go in as they are
    """

    def __init__(self, model: OffPolicyAlgorithm, normalization: dict[str | None, tuple] | None = None) -> None:
        super().__init__()
        self.policy = model.policy
        space = model.observation_space
        self.keys = list(space.spaces) if isinstance(space, spaces.Dict) else None
        action_space: Any = model.action_space
        self.low = th.nn.Buffer(th.as_tensor(action_space.low, dtype=th.float32))
        self.high = th.nn.Buffer(th.as_tensor(action_space.high, dtype=th.float32))
        self.normalization = normalization or {}

    def _normalize(self, key: str | None, obs: th.Tensor) -> th.Tensor:
        if key not in self.normalization:
            return obs
        mean, var, epsilon, clip = self.normalization[key]
        scaled = (obs - th.as_tensor(mean, dtype=th.float32)) / th.sqrt(th.as_tensor(var, dtype=th.float32) + epsilon)
        return th.clamp(scaled, -clip, clip)

    def forward(self, *observations: th.Tensor) -> th.Tensor:
        if self.keys is None:
            obs: Any = self._normalize(None, observations[0])
        else:
            obs = {key: self._normalize(key, value) for key, value in zip(self.keys, observations, strict=True)}
        actor: Any = self.policy.actor
        if hasattr(actor, "get_action_dist_params"):  # SAC: predict(deterministic=True) is the squashed mean
            mean, _, _ = actor.get_action_dist_params(obs)
            action = th.tanh(mean)
        else:  # DDPG, TD3: the actor's tanh output
            action = actor(obs)
        # SB3's predict: a squashed action in [-1, 1] rescaled to the space's bounds.
        return self.low + 0.5 * (action + 1.0) * (self.high - self.low)


def normalization_of(vecnormalize_path: str | Path) -> dict[str | None, tuple]:
    """The observation statistics of a saved ``VecNormalize`` (rl-zoo3's ``vecnormalize.pkl``)."""
    import pickle

    with open(vecnormalize_path, "rb") as file:
        vec = pickle.load(file)  # the user's own file, as VecNormalize.load reads it
    if not vec.norm_obs:
        return {}
    stats = vec.obs_rms if isinstance(vec.obs_rms, dict) else {None: vec.obs_rms}
    keys = vec.norm_obs_keys if isinstance(vec.obs_rms, dict) else [None]
    return {k: (stats[k].mean, stats[k].var, vec.epsilon, vec.clip_obs) for k in keys}


def export_onnx(model: OffPolicyAlgorithm, path: str | Path, normalization: dict | None = None) -> Path:
    """Write ``model``'s deterministic actor to ``path`` (ONNX, batch dimension dynamic); return the path.

    Inputs: ``obs`` (flat), or one input per key of a ``Dict`` observation, float32 ``(batch, *shape)``; output
    ``action``, float32 ``(batch, n_actions)`` in the env's action units.
    """
    actor = OnnxActor(model, normalization).eval()
    space = model.observation_space
    samples: tuple[th.Tensor, ...]
    if isinstance(space, spaces.Dict):
        names = list(space.spaces)
        samples = tuple(th.zeros((1, *(space.spaces[k].shape or ())), dtype=th.float32) for k in names)
    elif isinstance(space, spaces.Box):
        names, samples = ["obs"], (th.zeros((1, *space.shape), dtype=th.float32),)
    else:
        raise ValueError(f"export takes Box or Dict observations, got {space}")
    path = Path(path)
    with th.no_grad():
        th.onnx.export(
            actor,
            samples,
            str(path),
            input_names=names,
            output_names=["action"],
            # forward(*observations): one tuple of inputs, the batch dimension of each free.
            dynamic_shapes=(tuple({0: th.export.Dim("batch")} for _ in names),),
            dynamo=True,  # torch.export (the TorchScript exporter is deprecated since PyTorch 2.9)
            verbose=False,
        )
    return path


class OnnxPolicy:
    """An exported actor on onnxruntime, with SB3's ``predict`` signature (one thread by default).

    :param path: the ``.onnx`` file
    :param threads: onnxruntime's intra-op threads
    """

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = threads
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.names = [i.name for i in self.session.get_inputs()]

    def predict(self, observation: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        if isinstance(observation, dict):
            feeds = {name: np.asarray(observation[name], dtype=np.float32) for name in self.names}
        else:
            feeds = {self.names[0]: np.asarray(observation, dtype=np.float32)}
        single = next(iter(feeds.values())).ndim == len(self.session.get_inputs()[0].shape) - 1
        if single:
            feeds = {k: v[None] for k, v in feeds.items()}
        action = self.session.run(["action"], feeds)[0]
        return (action[0] if single else action), None


def check_parity(model: OffPolicyAlgorithm, path: str | Path, n: int = 1000, seed: int = 0) -> float:
    """The largest absolute difference between onnxruntime's actions and ``model.predict(obs, deterministic=True)``
    on ``n`` observations drawn from the observation space (seeded)."""
    space = model.observation_space
    space.seed(seed)
    batch = [space.sample() for _ in range(n)]
    if isinstance(space, spaces.Dict):
        obs: Any = {k: np.stack([o[k] for o in batch]).astype(np.float32) for k in space.spaces}
    else:
        obs = np.stack(batch).astype(np.float32)
    expected = act(model, obs)  # normalised as the model trained, where it did: what the exported actor folds in
    actual, _ = OnnxPolicy(path).predict(obs)
    return float(np.abs(np.asarray(actual) - np.asarray(expected)).max())
