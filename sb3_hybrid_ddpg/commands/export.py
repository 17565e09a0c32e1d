"""``export``: the deterministic actor of a saved model as ONNX (:mod:`sb3_hybrid_ddpg.export`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..config import NORMALIZATION, resolve_env_id
from ..evaluation import load_model
from ..factory import make_env
from .common import (
    DEFAULT_ENV,
    UsageError,
    import_packages,
    model_path_of,
    require_extra,
    trained_env_kwargs,
    writable_folder,
)


def export_command(args: argparse.Namespace) -> None:
    """``export RUN_OR_MODEL --format onnx``: the deterministic actor as ONNX, checked against ``predict``."""
    require_extra("export", "export")
    from ..export import check_parity, export_onnx, normalization_of

    model_path = model_path_of(args.model)
    run_file = model_path.parent / "run.json"
    run = json.loads(run_file.read_text()) if run_file.is_file() else {}
    import_packages(run.get("gym_packages", []))
    algo = args.algo or run.get("algo", "ddpg")
    if run.get("backend", "sb3") != "sb3":
        raise UsageError(f"export takes SB3 (PyTorch) models; {model_path} was trained with {run['backend']}")
    out = Path(args.output) if args.output else model_path.with_name("actor.onnx")
    if out.suffix != ".onnx":
        raise UsageError(f"--output: {args.output} must end in .onnx")
    writable_folder("--output", out.parent)
    if out.exists() and not args.overwrite:
        raise UsageError(f"--output: {out} exists: pass --overwrite to replace it, or another --output")
    env = make_env(
        resolve_env_id(args.env or run.get("env_id", DEFAULT_ENV)), "original", env_kwargs=trained_env_kwargs(run)
    )
    try:
        model = load_model(model_path, algo, env)
    finally:
        env.close()
    vecnormalize = model_path.with_name(NORMALIZATION)  # rl-zoo3's layout: the statistics beside the model
    export_onnx(model, out, normalization_of(vecnormalize) if vecnormalize.is_file() else None)
    difference = check_parity(model, out)
    print(f"wrote {out}: {algo.upper()} actor, largest difference from predict on 1000 observations {difference:.1e}")
