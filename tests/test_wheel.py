"""The wheel as users get it: built, checked, installed into a fresh venv and used from an empty folder.

Run with ``make test-wheel`` (``pytest -m wheel``; part of ``make test``): it installs torch's CPU build, the core
and then the extras from the package index, a few minutes.
"""

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TORCH = os.environ.get("TORCH", "torch==2.13.0")  # the Makefile's CPU build: a plain "torch" pulls CUDA's
#: torch's GPU libraries, left out of the count as the issue counted (they come with a CUDA build of torch only).
GPU_PREFIXES = ("nvidia", "cuda", "triton")
CORE_LIMIT = 20  # SB3's 15 distributions without torch's GPU libraries, plus what the env needs

pytestmark = [pytest.mark.wheel, pytest.mark.xdist_group("builds")]  # beside tests/test_packaging.py's build

CORE_USE = """
import sys, gymnasium as gym, numpy as np
import sb3_hybrid_ddpg
from sb3_hybrid_ddpg import EpisodeRankedHerReplayBuffer, HybridRewardWrapper, RewardRankedReplayBuffer
from stable_baselines3 import DDPG
assert "tensorboard" not in sys.modules and "optuna" not in sys.modules
env = HybridRewardWrapper(gym.make("KukaReach-v0", max_episode_steps=50))
DDPG("MlpPolicy", env, replay_buffer_class=RewardRankedReplayBuffer, learning_starts=50, buffer_size=1000,
     policy_kwargs=dict(net_arch=[16]), seed=0).learn(150)
goal = gym.make("KukaReachGoal-v0", max_episode_steps=50)
DDPG("MultiInputPolicy", goal, replay_buffer_class=EpisodeRankedHerReplayBuffer, learning_starts=60,
     buffer_size=1000, policy_kwargs=dict(net_arch=[16]), seed=0).learn(150)
print(sb3_hybrid_ddpg.__file__)
"""


def run(*args, cwd, check=True):
    done = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True, check=False)
    if check and done.returncode:
        raise AssertionError(f"{args} failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}")
    return done


def test_the_wheel_works_outside_the_checkout(tmp_path):
    dist = tmp_path / "dist"
    run(sys.executable, "-m", "build", "--no-isolation", "--outdir", dist, ROOT, cwd=tmp_path)
    (wheel,) = dist.glob("sb3_hybrid_ddpg-*.whl")
    (sdist,) = dist.glob("sb3_hybrid_ddpg-*.tar.gz")
    assert "PASSED" in run(sys.executable, "-m", "twine", "check", wheel, sdist, cwd=tmp_path).stdout
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    empty = tmp_path / "empty"
    empty.mkdir()
    pip = [python, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    run(*pip, TORCH, cwd=empty)
    run(*pip, wheel, cwd=empty)
    listed = json.loads(run(python, "-m", "pip", "list", "--format", "json", cwd=empty).stdout)
    names = sorted(p["name"] for p in listed if p["name"] != "pip" and not p["name"].lower().startswith(GPU_PREFIXES))
    print(f"core: {len(names)} distributions: {names}")
    assert len(names) <= CORE_LIMIT, names
    # The parts on the core alone, and the package imported from the venv, not from the source tree.
    path = run(python, "-c", CORE_USE, cwd=empty).stdout.strip().splitlines()[-1]
    assert path.startswith(str(env_dir)) and not path.startswith(str(ROOT))
    refused = run(python, "-m", "sb3_hybrid_ddpg", "train", "--timesteps", "300", cwd=empty, check=False)
    assert refused.returncode == 2 and "pip install 'sb3-hybrid-ddpg[extra]'" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    refused = run(python, "-m", "sb3_hybrid_ddpg.zoo", "train", cwd=empty, check=False)
    assert refused.returncode == 2 and "pip install 'sb3-hybrid-ddpg[zoo]'" in refused.stderr
    # With the extras: train and evaluate from the packaged YAML, and rl-zoo3 with the packaged hyperparameters.
    run(*pip, f"{wheel}[extra,zoo]", cwd=empty)
    tiny = json.dumps({"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}})
    args = ["--timesteps", "300", "--eval-episodes", "2", "--no-progress-bar", "--output-dir", "run"]
    trained = run(python, "-m", "sb3_hybrid_ddpg", "train", *args, "--hyperparams", tiny, cwd=empty)
    assert "success rate" in trained.stdout
    assert (
        "success rate" in run(python, "-m", "sb3_hybrid_ddpg", "evaluate", "run", "--episodes", "2", cwd=empty).stdout
    )
    conf = run(python, "-m", "sb3_hybrid_ddpg", "hyperparams", "--algo", "ddpg", cwd=empty).stdout.strip()
    assert conf.startswith(str(env_dir)) and Path(conf).is_file()
    zoo = run(
        python, "-m", "rl_zoo3.train", "--algo", "ddpg", "--env", "KukaReach-v0", "--gym-packages", "sb3_hybrid_ddpg",
        "--conf-file", conf, "-n", "200", "--eval-freq", "-1", "--log-folder", "logs", "--env-kwargs",
        "max_episode_steps:25", "-params", "learning_starts:50", "batch_size:16", cwd=empty,
    )  # fmt: skip
    assert (empty / "logs" / "ddpg" / "KukaReach-v0_1" / "KukaReach-v0.zip").is_file(), zoo.stderr[-2000:]
    # The exported actor: refused without its extra, naming it; with it, checked against predict.
    refused = run(python, "-m", "sb3_hybrid_ddpg", "export", "run", cwd=empty, check=False)
    assert refused.returncode == 2 and "pip install 'sb3-hybrid-ddpg[export]'" in refused.stderr
    run(*pip, f"{wheel}[export]", cwd=empty)
    exported = run(python, "-m", "sb3_hybrid_ddpg", "export", "run", cwd=empty).stdout
    assert (empty / "run" / "actor.onnx").is_file() and "largest difference from predict" in exported
    # SBX: refused without its extra, naming it; with it, a run trained and tested on SBX's DDPG (run.json says so).
    sbx_args = [*args[:-1], "sbx_run", "--hyperparams", tiny, "--backend", "sbx"]
    refused = run(python, "-m", "sb3_hybrid_ddpg", "train", *sbx_args, cwd=empty, check=False)
    assert refused.returncode == 2 and "pip install 'sb3-hybrid-ddpg[sbx]'" in refused.stderr
    run(*pip, f"{wheel}[sbx]", cwd=empty)
    assert "success rate" in run(python, "-m", "sb3_hybrid_ddpg", "train", *sbx_args, cwd=empty).stdout
    assert json.loads((empty / "sbx_run" / "run.json").read_text())["backend"] == "sbx"
    assert (
        "success rate"
        in run(python, "-m", "sb3_hybrid_ddpg", "evaluate", "sbx_run", "--episodes", "2", cwd=empty).stdout
    )
    assert not any(empty.glob("*.egg-info"))  # nothing was built in the user's folder
