"""``evaluate``: deterministic test episodes of a saved model in the env its run trained in, with its figures."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym

from ..config import resolve_env_id
from ..envs.quiet import quiet_output
from ..evaluation import Arm, evaluate, load_model
from ..factory import make_env
from ..plots import plot_test_episodes, record_gif
from ..rundir import save_json
from .common import (
    DEFAULT_ENV,
    UsageError,
    import_packages,
    json_argument,
    model_path_of,
    one_line,
    print_result,
    require_extra,
    trained_env_kwargs,
    use_backend,
    writable_folder,
)


def _outputs(args: argparse.Namespace) -> list[tuple[str, str | None, str]]:
    return [("--plot", args.plot, ".png"), ("--json", args.json, ".json")]


def _new_output(option: str, value: str | None, suffix: str) -> Path | None:
    """A file that evaluate writes: a new one (a file already there is the user's), in a folder that exists."""
    if value is None:
        return None
    path = Path(value)
    if path.suffix.lower() != suffix:
        raise UsageError(f"{option}: {value} must end in {suffix}")
    if path.exists():
        raise UsageError(f"{option}: {value} exists; name a new file (evaluate does not overwrite one)")
    if not path.parent.is_dir():
        raise UsageError(f"{option}: folder {path.parent} does not exist")
    writable_folder(option, path.parent)
    return path


def evaluate_command(args: argparse.Namespace) -> dict[str, Any]:
    import_packages(args.gym_packages)
    model_path = model_path_of(args.model)
    gif = Path(args.gif) if args.gif else None
    if gif is not None:
        require_extra("evaluate --gif", "extra")
        if gif.suffix.lower() != ".gif":
            raise UsageError(f"--gif: {args.gif} must end in .gif (the file written is a GIF)")
        if not gif.parent.is_dir():
            raise UsageError(f"--gif: folder {gif.parent} does not exist")
        writable_folder("--gif", gif.parent)
    outputs = {name: path for name, value, suffix in _outputs(args) if (path := _new_output(name, value, suffix))}
    if "--plot" in outputs:
        require_extra("evaluate --plot", "extra")
    run_file = model_path.parent / "run.json"
    run = json.loads(run_file.read_text()) if run_file.is_file() else {}
    if not args.gym_packages:
        import_packages(run.get("gym_packages", []))  # the modules that registered the run's env
    algo = args.algo or run.get("algo", "ddpg")
    backend = args.backend or run.get("backend", "sb3")
    use_backend(backend, None)
    env_id = resolve_env_id(args.env or run.get("env_id", DEFAULT_ENV))  # unknown: a bad argument (exit 2)
    if gif is not None:  # before the test episodes: a display that cannot render fails now, not after them
        check_rendering(env_id)
    saved = _saved_algorithm(model_path)
    if args.algo and saved and args.algo not in saved:
        raise UsageError(f"--algo {args.algo}: {model_path} holds a {' or '.join(a.upper() for a in saved)} model")
    # The run's own env (control mode, sensors: what the policy acts in and observes) but its training episode
    # limit, as train's eval.json; --env-kwargs on top.
    test_kwargs = {**trained_env_kwargs(run), **(json_argument("--env-kwargs", args.env_kwargs) or {})}
    env = make_env(env_id, "original", env_kwargs=test_kwargs)
    if outputs and Arm.of(env.envs[0]) is None:  # type: ignore[attr-defined]
        raise UsageError(f"{' / '.join(outputs)}: the arm figures need one of this package's reach envs, not {env_id}")
    if not (args.env or run):
        _check_spaces(model_path, env, env_id)
    model = load_model(model_path, algo, env, backend)
    if args.max_episode_steps is not None:
        test_kwargs["max_episode_steps"] = args.max_episode_steps
    if args.hold is not None:  # reach and hold: reaching the target does not end a test episode
        test_kwargs.setdefault("end_on_success", False)
    result = evaluate(
        model,
        env_id,
        n_episodes=args.episodes,
        env_kwargs=test_kwargs,
        hold_time=args.hold,
        hold_radius=args.hold_radius,
        keep_episodes=bool(outputs),
    )
    episodes = result.pop("per_episode", None)
    print_result(result, model_path)
    if "--plot" in outputs:
        plot_test_episodes(episodes, result, outputs["--plot"], f"{algo.upper()} on {env_id}")
        print(f"wrote {outputs['--plot']}")
    if "--json" in outputs:  # the figures, each test episode's without its step-by-step trace
        per_episode = [{k: v for k, v in e.items() if k != "distance"} for e in episodes]
        save_json(
            outputs["--json"],
            {
                **result,
                "model": str(model_path),
                "env_id": env_id,
                "env_kwargs": test_kwargs,
                "per_episode": per_episode,
            },
        )
        print(f"wrote {outputs['--json']}")
    if gif is not None:
        size = {"render_width": 480, "render_height": 360} if env_id.startswith("KukaReach") else {}
        episodes = args.record_episodes or min(4, args.episodes)
        frames = record_gif(model, env_id, gif, episodes, args.gif_max_steps, env_kwargs=size)
        print(f"wrote {gif}: the first {episodes} test episodes, {frames} frames")
    return result


#: The SB3 policy module each algorithm saves (DDPG is TD3 with one critic and no target smoothing).
_POLICY_MODULES = {"stable_baselines3.td3.policies": ("ddpg", "td3"), "stable_baselines3.sac.policies": ("sac",)}


def _saved_algorithm(model_path: Path) -> tuple[str, ...]:
    """The algorithms whose policy ``model.zip`` holds, read from its ``data`` (empty if it cannot tell)."""
    import zipfile

    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        return _POLICY_MODULES.get(data["policy_class"]["__module__"], ())
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return ()


def _check_spaces(model_path: Path, env: Any, env_id: str) -> None:
    """A model without its run.json, evaluated on the default env: say to pass --env when the spaces differ."""
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(model_path, load_data=True, device="cpu")
    except Exception:
        return  # loading says what is wrong with the file
    if data and data.get("observation_space") != env.observation_space:
        raise UsageError(
            f"{model_path} was not trained on {env_id} (its observations differ) and has no run.json beside it to "
            "say which env: pass --env"
        )


def check_rendering(env_id: str) -> None:
    """Render one frame of ``env_id`` or refuse: MuJoCo envs without a display need an off-screen GL backend."""
    try:
        with quiet_output(stderr=False):
            env = gym.make(env_id, render_mode="rgb_array")
        try:
            env.reset(seed=0)
            env.render()
        finally:
            env.close()
    except Exception as error:
        mujoco = "mujoco" in str(getattr(gym.spec(env_id), "entry_point", "")).lower() or "mujoco" in repr(error)
        hint = " (MuJoCo without a display: set MUJOCO_GL=egl or MUJOCO_GL=osmesa)" if mujoco else ""
        raise UsageError(f"--gif: {env_id} cannot render here{hint}: {one_line(error)[:200]}") from None
