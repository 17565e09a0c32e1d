import json
import os
import signal
import subprocess
import sys
import time

import pytest
from stable_baselines3 import DDPG

from sb3_hybrid_ddpg.cli import main
from sb3_hybrid_ddpg.training import VARIANTS, build_model, evaluate, load_hyperparams, make_env, wilson_interval

FAST = ["--timesteps", "300", "--eval-episodes", "2", "--no-progress-bar"]


def test_train_writes_everything_and_evaluate_reads_it(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), "--save-replay-buffer", *FAST])
    for name in ("model.zip", "replay_buffer.pkl", "learning_curve.png", "eval.json", "run.json"):
        assert (out / name).is_file(), name
    assert any((out / "tb").rglob("events.out.tfevents.*"))
    result = json.loads((out / "eval.json").read_text())
    assert result["episodes"] == 2 and 0 <= result["success_rate"] <= 1
    assert "success rate" in capsys.readouterr().out
    gif = tmp_path / "episodes.gif"
    main(["evaluate", str(out / "model.zip"), "--episodes", "1", "--gif", str(gif), "--record-episodes", "1"])
    assert gif.stat().st_size > 1000
    assert "mean final distance" in capsys.readouterr().out


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_every_variant_and_algo_builds_and_learns(variant, algo):
    hp = {**load_hyperparams("ddpg"), "learning_starts": 20, "batch_size": 16, "buffer_size": 200}
    hp["policy_kwargs"] = {"net_arch": [16]}
    if algo == "sac":
        hp.pop("noise_type")
    env = make_env("KukaReach-v0", variant, n_envs=2, seed=0, env_kwargs={"max_episode_steps": 20})
    model = build_model(algo, env, variant, hp, seed=0)
    model.learn(40)
    ranked = type(model.replay_buffer).__name__ == "RewardRankedReplayBuffer"
    assert ranked == VARIANTS[variant]["ranked_buffer"]
    env.close()


def test_bad_variant_is_rejected():
    with pytest.raises(ValueError, match="variant"):
        make_env("KukaReach-v0", "best")


@pytest.mark.parametrize(
    ("env_id", "policy"), [("KukaReach-v0", "MlpPolicy"), ("KukaReachGoal-v0", "MultiInputPolicy")]
)
def test_batched_evaluation_runs_the_same_episodes_as_one_by_one(env_id, policy):
    model = DDPG(policy, make_env(env_id, "original", seed=0), seed=0)
    limit = {"max_episode_steps": 15}
    one_by_one = evaluate(model, env_id, n_episodes=5, env_kwargs=limit, batch=1)
    batched = evaluate(model, env_id, n_episodes=5, env_kwargs=limit, batch=3)
    assert batched == pytest.approx(one_by_one, rel=1e-5)
    other_seeds = evaluate(model, env_id, n_episodes=5, env_kwargs=limit, seed=0)
    assert other_seeds["mean_final_distance"] != pytest.approx(one_by_one["mean_final_distance"], rel=1e-5)


def test_wilson_interval():
    low, high = wilson_interval(50, 100)
    assert low == pytest.approx(0.404, abs=1e-3) and high == pytest.approx(0.596, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_ctrl_c_saves_a_checkpoint_that_resume_continues(tmp_path):
    out = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "sb3_hybrid_ddpg",
        "train",
        "--output-dir",
        str(out),
        "--no-progress-bar",
        "--eval-episodes",
        "1",
    ]
    process = subprocess.Popen(
        [*command, "--timesteps", "100000"],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.time() + 120
    while not (out / "run.json").exists() and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(3)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "--resume" in err
    assert (out / "checkpoint.zip").is_file() and (out / "checkpoint_replay_buffer.pkl").is_file()
    interrupted_at = DDPG.load(out / "checkpoint.zip").num_timesteps
    assert interrupted_at > 0
    done = subprocess.run(
        [*command, "--timesteps", str(interrupted_at + 150), "--resume"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"resuming from {out / 'checkpoint.zip'} at {interrupted_at} steps, 150 to go" in done.stdout
    assert DDPG.load(out / "model.zip").num_timesteps == interrupted_at + 150


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="no checkpoint"):
        main(["train", "--output-dir", str(tmp_path), "--resume", *FAST])
