"""What the commands share: their one-line errors, the stop signals' exits, the extras, the threads and backend,
the run folder's records read back."""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import signal
import sys
from pathlib import Path
from typing import Any

DEFAULT_ENV = "KukaReach-v0"


class UsageError(ValueError):
    """A bad argument: one line on stderr and exit status 2."""


class Stopped(KeyboardInterrupt):
    """A stop signal other than Ctrl-C (SIGTERM from ``timeout``, ``docker stop``, Slurm, systemd; SIGHUP), raised
    where SIGINT raises :class:`KeyboardInterrupt`, so that a run saves its checkpoint whichever signal stops it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def stopped_by(stop: KeyboardInterrupt) -> str:
    return f"stopped by {stop.args[0]}" if isinstance(stop, Stopped) else "interrupted"


def exit_status(stop: KeyboardInterrupt) -> int:
    """The shell's convention: 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM)."""
    return 128 + (stop.signum if isinstance(stop, Stopped) else signal.SIGINT)


def one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def import_packages(names: list[str]) -> None:
    """``--gym-packages``: import the modules that register the env ids (rl-zoo3's option of the same name)."""
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as error:
            raise UsageError(f"--gym-packages: cannot import {name!r} ({error})") from error


#: The modules each extra brings (pyproject.toml), checked before a command that needs them starts.
EXTRAS = {
    "extra": ("tensorboard", "matplotlib", "tqdm", "rich"),
    "tune": ("optuna", "matplotlib"),
    "export": ("onnx", "onnxruntime"),
    "sbx": ("sbx", "jax"),
}


def require_extra(what: str, extra: str) -> None:
    """One line naming the extra to install when a module of ``extra`` is missing (exit status 2)."""
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise UsageError(f"{what} needs {', '.join(missing)}: pip install 'sb3-hybrid-ddpg[{extra}]'")


def use_backend(backend: str, threads: int | None) -> None:
    """``--backend``'s extra checked, and ``--threads`` applied to it: torch's threads, and JAX's where it is SBX (its
    CPU client reads ``XLA_FLAGS`` once, at the first computation; a user's own ``XLA_FLAGS`` is left as it is).
    ``threads`` None (``evaluate``, which has no ``--threads``): the libraries' own defaults."""
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    if backend == "sbx":
        require_extra("--backend sbx", "sbx")
        if threads == 1:
            os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")


def writable_folder(option: str, folder: Path) -> None:
    """Refuse up front a folder the command could write into only after its work is done."""
    existing = next(p for p in [folder, *folder.parents] if p.exists())
    if not existing.is_dir():
        raise UsageError(f"{option}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{option}: cannot write into {existing} (permission denied)")


def warn_learning_starts(timesteps: int, hyperparams: dict[str, Any]) -> None:
    learning_starts = int(hyperparams.get("learning_starts", 100))
    if timesteps <= learning_starts:
        print(f"warning: timesteps {timesteps} <= learning_starts {learning_starts}: no gradient step", file=sys.stderr)


def print_result(result: dict[str, Any], model_path: Path) -> None:
    parts = []
    if "success_rate" in result:
        low, high = result["success_ci_low"], result["success_ci_high"]
        parts.append(f"success rate {result['success_rate']:.1%} (95% CI {low:.1%}-{high:.1%})")
    parts.append(f"mean return {result['mean_return']:.2f} over {result['episodes']} test episodes")
    parts.append(f"mean episode length {result['mean_episode_length']:.1f} steps")
    if "mean_final_distance" in result:
        parts.append(f"mean final distance {result['mean_final_distance'] * 100:.1f} cm")
    if "final_error_mm_median" in result:
        parts.append(
            f"final error {result['final_error_mm_median']:.0f} mm (95th percentile {result['final_error_mm_p95']:.0f})"
        )
    if "hold_rate" in result:
        parts.append(
            f"held {result['hold_time_s']:g} s within {result['radius_mm']:.0f} mm in {result['hold_rate']:.1%}"
        )
    print(f"{model_path}: {', '.join(parts)}")


def json_argument(name: str, text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise UsageError(f"{name}: not valid JSON ({error})") from None
    if not isinstance(value, dict):
        raise UsageError(f"{name}: expected a JSON object such as '{{\"batch_size\": 64}}', got {text}")
    return value


def model_path_of(given: str) -> Path:
    """The model.zip of a run folder, or a model file (with or without .zip, as SB3's load takes it)."""
    path = Path(given)
    if path.is_dir():  # a run folder
        if not (path / "model.zip").is_file():
            state = f"its run is {run_status(path)}" if (path / "run.json").is_file() else "no run of train"
            raise UsageError(f"model: {given} holds no model.zip ({state}); give a run folder or a model.zip")
        path = path / "model.zip"
    if not path.is_file() and path.suffix != ".zip" and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise UsageError(f"model: no such file: {given}")
    return path


def run_status(folder: Path) -> str:
    try:
        return str(json.loads((folder / "run.json").read_text()).get("status", "of unknown status"))
    except (OSError, ValueError, AttributeError):
        return "unreadable"


def trained_env_kwargs(run: dict[str, Any]) -> dict[str, Any]:
    """The env keywords a run trained with (``run.json``), less its training episode limit."""
    return {k: v for k, v in (run.get("hyperparams", {}).get("env_kwargs") or {}).items() if k != "max_episode_steps"}
