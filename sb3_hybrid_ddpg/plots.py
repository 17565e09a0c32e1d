"""The package's figures: a run's learning curve (``train``), its test episodes (``evaluate --plot``), a GIF of
them (``evaluate --gif``) and the paper's sweeps (``tune --sweep``)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from .evaluation import act

if TYPE_CHECKING:
    import optuna


def trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """The mean of each value and the ``window - 1`` before it (fewer at the start): one point per value."""
    total = np.cumsum(np.concatenate([[0.0], values]))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(0, ends - window)
    return (total[ends] - total[starts]) / (ends - starts)


def plot_learning_curve(episodes: list[dict[str, Any]], path: Path, title: str) -> None:
    """Training success rate (or return, for an env without ``is_success``), 20-episode mean, against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key = "is_success" if episodes and all("is_success" in e for e in episodes) else "return"
    steps = np.array([e["timesteps"] for e in episodes])
    values = np.array([e[key] for e in episodes], dtype=float)
    window = max(1, min(20, len(values)))
    figure, axis = plt.subplots(figsize=(6, 3.5))
    if len(values):
        # A point per episode, so that a short run shows too (a plain 20-episode mean has none below 20 episodes).
        axis.plot(steps, trailing_mean(values, window), marker="." if len(values) < 50 else None)
    axis.set_xlabel("env steps")
    axis.set_ylabel(f"training {'success rate' if key == 'is_success' else 'return'} ({window}-episode mean)")
    if key == "is_success":
        axis.set_ylim(-0.02, 1.02)
    axis.set_title(title)
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)


def plot_test_episodes(episodes: list[dict[str, Any]], result: dict[str, Any], path: Any, title: str) -> None:
    """The error over time of every test episode (median and 5-95 % band across them, the radius) and the
    final-error distribution in millimetres (median and 95th percentile marked): ``evaluate --plot``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    radius = result["radius_mm"]
    figure, (over_time, finals) = plt.subplots(1, 2, figsize=(10, 3.8))
    longest = max(len(e["distance"]) for e in episodes)
    # An episode that ended early (reached, with end_on_success) keeps its last error to the end of the plot.
    padded = np.array([np.pad(e["distance"], (0, longest - len(e["distance"])), mode="edge") for e in episodes])
    seconds = result["control_period_s"] * np.arange(1, longest + 1)
    low, median, high = 1000 * np.percentile(padded, [5, 50, 95], axis=0)
    over_time.fill_between(seconds, low, high, alpha=0.3, label="5-95 % of episodes")
    over_time.plot(seconds, median, label="median")
    over_time.axhline(radius, color="k", linestyle="--", linewidth=1, label=f"radius {radius:g} mm")
    over_time.set(xlabel="time (s)", ylabel="distance to target (mm)", yscale="log")
    over_time.legend(fontsize=8)
    errors = 1000 * np.array([e["final_error"] for e in episodes])
    finals.hist(errors, bins=min(30, max(5, len(errors) // 3)))
    for value, style, name in [
        (result["final_error_mm_median"], "-", "median"),
        (result["final_error_mm_p95"], ":", "95th percentile"),
        (radius, "--", "radius"),
    ]:
        finals.axvline(value, color="k", linestyle=style, linewidth=1, label=f"{name} {value:.0f} mm")
    finals.set(xlabel="final error (mm)", ylabel="test episodes")
    finals.legend(fontsize=8)
    held = f", held {result['hold_time_s']:g} s in {result['hold_rate']:.0%}" if "hold_rate" in result else ""
    figure.suptitle(f"{title}, {len(episodes)} test episodes: within {radius:g} mm in {result['reach_rate']:.0%}{held}")
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)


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
    """Write a GIF of ``n_episodes`` whole deterministic test episodes (seeds ``seed + i``, as
    :func:`~sb3_hybrid_ddpg.evaluation.evaluate`).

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


def plot_sweep(study: optuna.Study, path: Path) -> None:
    """Figs. 7-10: convergence episode and number of training successes per value of each constant; the paper's
    value (the wrapper's default) in orange."""
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState

    from .presets import PRESETS
    from .trials import SWEEP_VALUES

    paper = PRESETS["paper"]
    trials = [t for t in study.trials if t.state == TrialState.COMPLETE and "constant" in t.params]
    figure, axes = plt.subplots(1, len(SWEEP_VALUES), figsize=(4 * len(SWEEP_VALUES), 3.2))
    for axis, name in zip(axes, SWEEP_VALUES, strict=True):
        rows = sorted((t.user_attrs["value"], t) for t in trials if t.params["constant"] == name)
        labels = [f"{v:g}" for v, _ in rows]
        colors = ["tab:orange" if v == paper[name] else "tab:blue" for v, _ in rows]
        axis.bar(labels, [t.user_attrs.get("training_successes", 0) for _, t in rows], color=colors)
        axis.set_title(f"{name} (paper: {paper[name]:g})")
        axis.set_ylabel("training successes")
        twin = axis.twinx()
        twin.plot(labels, [t.user_attrs.get("convergence_episode") or np.nan for _, t in rows], "o-", color="tab:red")
        twin.set_ylabel("convergence episode", color="tab:red")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
