import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import torch
import yaml
from stable_baselines3 import DDPG
from stable_baselines3.common.monitor import load_results
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from sb3_hybrid_ddpg.cli import main
from sb3_hybrid_ddpg.config import REWARDS, VARIANTS, load_hyperparams, variant_of
from sb3_hybrid_ddpg.evaluation import evaluate, wilson_interval
from sb3_hybrid_ddpg.factory import build_model, make_env

# Tiny networks and short episodes: the command line and the run folder are under test, not learning.
TINY = {
    "policy_kwargs": {"net_arch": [16]},
    "learning_starts": 50,
    "batch_size": 16,
    "env_kwargs": {"max_episode_steps": 50},
}
TUNED = Path(__file__).resolve().parents[1] / "hyperparams" / "ddpg_kuka_tuned.yml"
HER_KWARGS = '{{"replay_buffer_kwargs": {{{}}}}}'
HYBRID = '{{"env_wrapper": [{{"sb3_hybrid_ddpg.wrappers.HybridRewardWrapper": {{{}}}}}]}}'
FAST = ["--timesteps", "300", "--eval-episodes", "2", "--no-progress-bar", "--hyperparams", json.dumps(TINY)]


def strict_json(path):
    def refuse(constant):
        raise ValueError(f"{path} holds {constant}")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


def cli(*args, cwd=None):
    """The installed command in a subprocess: exit status, stdout, stderr."""
    done = subprocess.run(
        [sys.executable, "-m", "sb3_hybrid_ddpg", *args], capture_output=True, text=True, cwd=cwd, check=False
    )
    return done.returncode, done.stdout, done.stderr


def test_train_writes_what_the_docs_list_and_evaluate_reads_it(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), "--save-replay-buffer", *FAST])
    for name in ("model.zip", "replay_buffer.pkl", "learning_curve.png", "eval.json", "run.json", "episodes.json"):
        assert (out / name).is_file(), name
    assert not (out / "checkpoints").exists()
    result = strict_json(out / "eval.json")
    # The rate is a count over the 2 test episodes, its interval that count's Wilson interval (scipy's, at z 1.96).
    successes = result["success_rate"] * 2
    assert result["episodes"] == 2 and successes in (0, 1, 2)
    ci = scipy.stats.binomtest(round(successes), 2).proportion_ci(method="wilson")
    np.testing.assert_allclose([result["success_ci_low"], result["success_ci_high"]], [ci.low, ci.high], atol=1e-4)
    assert "success rate" in capsys.readouterr().out
    # SB3's and rl-zoo3's readers: monitor files and progress.csv; one monitor row per logged episode.
    monitor = load_results(str(out))
    episodes = strict_json(out / "episodes.json")
    assert len(monitor) == len(episodes) == 300 // 50
    assert list(monitor["l"]) == [e["length"] for e in episodes]
    assert "time/total_timesteps" in (out / "progress.csv").read_text().splitlines()[0]
    tags = EventAccumulator(str(out / "tb")).Reload().Tags()["scalars"]
    assert "rollout/success_rate" in tags
    assert not any(t.startswith("reward_terms/") for t in tags)  # a native-reward run: no hybrid terms
    run = strict_json(out / "run.json")
    assert run["status"] == "finished" and run["reward"] == "native" and "env_wrapper" not in run["hyperparams"]
    assert run["buffer"]["class"] == "sb3_hybrid_ddpg.buffers.RewardRankedReplayBuffer"
    shipped = load_hyperparams("ddpg")["replay_buffer_kwargs"]  # what was built is what the entry ships
    assert {key: run["buffer"]["kwargs"][key] for key in shipped} == shipped
    assert run["versions"]["stable-baselines3"] and run["env_id"] == "KukaReach-v0"
    gif = tmp_path / "episodes.gif"
    main(
        [
            "evaluate",
            str(out / "model.zip"),
            "--episodes",
            "1",
            "--gif",
            str(gif),
            "--gif-max-steps",
            "10",
        ]
    )
    from PIL import Image

    printed = capsys.readouterr().out
    # --record-episodes defaults to at most --episodes, and the frame count is the written GIF's.
    with Image.open(gif) as written:
        assert f"the first 1 test episodes, {written.n_frames} frames" in printed
    assert "mean final distance" in printed
    # Issue #44: the figures a roboticist reads, as a plot and a JSON file, each a new file the command writes.
    figure, figures = tmp_path / "eval.png", tmp_path / "eval.json"
    hold = ["--episodes", "3", "--hold", "0.2", "--max-episode-steps", "20"]
    main(["evaluate", str(out), *hold, "--plot", str(figure), "--json", str(figures)])
    with Image.open(figure) as written:
        assert written.size[0] > 600
    result = strict_json(figures)
    assert len(result["per_episode"]) == 3 and result["env_kwargs"]["end_on_success"] is False
    assert result["control_period_s"] == pytest.approx(1 / 30) and "distance" not in result["per_episode"][0]
    assert result["final_error_mm_median"] == pytest.approx(
        1000 * np.median([e["final_error"] for e in result["per_episode"]])
    )
    written = figures.read_bytes()
    code, _, err = cli("evaluate", str(out), *hold, "--json", str(figures))
    assert code == 2 and "exists" in err and figures.read_bytes() == written


def test_evaluate_tests_in_the_env_the_run_trained_in(tmp_path, capsys):
    """Issue #44: a run in Cartesian control (3 actions) with the pending action observed did not load in evaluate,
    which built the registered env (7 actions); the test env is the run's, less its training episode limit."""
    out = tmp_path / "run"
    env_kwargs = {"max_episode_steps": 50, "control_mode": "ee", "action_latency": 1, "observe_actions": 1}
    main(["train", "--output-dir", str(out), *FAST[:-1], json.dumps({**TINY, "env_kwargs": env_kwargs})])
    figures = tmp_path / "eval.json"
    main(["evaluate", str(out), "--episodes", "2", "--max-episode-steps", "30", "--json", str(figures)])
    written = strict_json(figures)["env_kwargs"]
    assert written == {"control_mode": "ee", "action_latency": 1, "observe_actions": 1, "max_episode_steps": 30}
    code, _, err = cli("evaluate", str(out), "--episodes", "1", "--env-kwargs", '{"observe_actions": 0}')
    assert code == 1 and "Observation spaces do not match" in err


def test_a_hybrid_run_records_its_reward_and_logs_its_terms(tmp_path):
    out = tmp_path / "run"
    main(["train", "--variant", "potential", "--output-dir", str(out), *FAST])
    run = strict_json(out / "run.json")
    assert run["reward"]["wrapper"] == "HybridRewardWrapper" and run["reward"]["zone_shaping"] == "potential"
    assert run["reward"]["sparse_reward"] == 30.0
    tags = EventAccumulator(str(out / "tb")).Reload().Tags()["scalars"]
    assert {"reward_terms/distance", "reward_terms/sparse", "reward_terms/zone"} <= set(tags)


def test_a_finished_run_is_never_overwritten(tmp_path):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), *FAST])
    model = (out / "model.zip").read_bytes()
    code, _, err = cli("train", "--output-dir", str(out), *FAST)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--resume" in err and "--overwrite" in err and "--output-dir" in err
    assert (out / "model.zip").read_bytes() == model
    code, _, err = cli("train", "--output-dir", str(out), "--resume", *FAST)
    assert code == 1 and "finished run" in err and (out / "model.zip").read_bytes() == model
    main(["train", "--output-dir", str(out), "--overwrite", *FAST, "--seed", "3"])
    assert strict_json(out / "run.json")["seed"] == 3


@pytest.mark.parametrize(
    ("args", "status", "names"),
    [
        (["train", "--timesteps", "0"], 2, "--timesteps"),
        (["train", "--timesteps", "-5"], 2, "--timesteps"),
        (["train", "--n-envs", "0"], 2, "--n-envs"),
        (["train", "--threads", "0"], 2, "--threads"),
        (["train", "--eval-episodes", "0"], 2, "--eval-episodes"),
        (["train", "--env", "NoSuchEnv-v0"], 2, "NoSuchEnv"),
        (["train", "--gym-packages", "no_such_module"], 2, "no_such_module"),
        (["train", "--hyperparams", "{bad"], 2, "--hyperparams"),
        (["train", "--her"], 2, "goal-conditioned"),
        (["train", "--her", "--variant", "original"], 2, "goal-conditioned"),
        (["train", "--resume"], 1, "no checkpoint"),
        (["evaluate", "missing/model.zip"], 2, "missing/model.zip"),
        (["evaluate", "broken.zip"], 1, "broken.zip"),
        (["evaluate", "run/model.zip", "--episodes", "-3"], 2, "--episodes"),
        (["evaluate", "run/model.zip", "--episodes", "0"], 2, "--episodes"),
        (["evaluate", "run/model.zip", "--gif", "missing/x.gif"], 2, "missing"),
        (["evaluate", "run/model.zip", "--gif", "x.gif", "--record-episodes", "0"], 2, "--record-episodes"),
        (["tune", "--storage", "not-a-url"], 2, "not-a-url"),
        (["tune", "--storage", "journal:"], 2, "journal:"),
        (["tune", "--storage", "sqlite:///missing_dir/x.db"], 2, "missing_dir"),
        (["tune", "--n-trials", "0"], 2, "--n-trials"),
        (["train", "--hyperparams", '{"n_steps": 3}'], 2, "n_steps"),
        # Issue #22: a typo in a buffer key trained at the default without a word; a key of another buffer too.
        (["train", "--hyperparams", '{"replay_buffer_kwargs": {"priority_wieght": 0.3}}'], 2, "priority_wieght"),
        (
            ["train", "--variant", "original", "--hyperparams", '{"replay_buffer_kwargs": {"priority_weight": 0.3}}'],
            2,
            "priority_weight not taken by ReplayBuffer",
        ),
        (["evaluate", "run"], 1, "run/model.zip"),
        (["evaluate", "run", "--env", "NoSuchEnv-v0"], 2, "NoSuchEnv"),
        # Issue #22: values SB3 takes without a word, rl-zoo3 keys train would not honour.
        (["train", "--hyperparams", '{"gamma": 5}'], 2, "gamma must be in (0, 1]"),
        (["train", "--hyperparams", '{"batch_size": 0}'], 2, "batch_size"),
        (["train", "--hyperparams", '{"policy_kwargs": {"net_arch": "x"}}'], 2, "net_arch"),
        (["train", "--hyperparams", '{"n_envs": 4}'], 2, "--n-envs"),
        (
            ["train", "--hyperparams", '{"env_wrapper": [{"sb3_hybrid_ddpg.wrappers.HybridRewardWrapper": {}}]}'],
            2,
            "native reward",
        ),
        # The sweep of issue #22, continued: values SB3 takes and then fails on inside training (after the run
        # folder was made), or trains on without learning, or ends in a traceback.
        (["train", "--seed", "-1"], 2, "--seed"),
        (["train", "--resume", "--overwrite"], 2, "exclude each other"),
        (["train", "--algo", "nope"], 2, "--algo"),
        (["train", "--hyperparams", "[1, 2]"], 2, "JSON object"),
        (["train", "--hyperparams", '{"tau": 2}'], 2, "tau must be in (0, 1]"),
        (["train", "--hyperparams", '{"buffer_size": 0}'], 2, "buffer_size"),
        (["train", "--hyperparams", '{"learning_starts": -5}'], 2, "learning_starts"),
        (["train", "--hyperparams", '{"train_freq": 0}'], 2, "train_freq"),
        (["train", "--hyperparams", '{"train_freq": [1, "epoch"]}'], 2, "train_freq"),
        (["train", "--hyperparams", '{"gradient_steps": 0}'], 2, "gradient_steps"),
        (["train", "--hyperparams", '{"noise_type": "bogus"}'], 2, "noise_type"),
        (["train", "--hyperparams", '{"noise_std": -1}'], 2, "noise_std"),
        (["train", "--hyperparams", '{"learning_rate": -1}'], 2, "learning_rate"),
        (["train", "--hyperparams", '{"learning_rate": "lin_abc"}'], 2, "lin_abc"),
        (["train", "--hyperparams", '{"unknown_key": 1}'], 2, "unknown_key"),
        (["train", "--hyperparams", '{"policy": "CnnPolicy"}'], 2, "CnnPolicy"),
        (["train", "--hyperparams", '{"policy_kwargs": {"bogus": 1}}'], 2, "bogus"),
        (["train", "--hyperparams", '{"policy_kwargs": "dict(net_arch=[-3])"}'], 2, "net_arch"),
        (["train", "--hyperparams", '{"env_kwargs": {"bogus": 1}}'], 2, "bogus"),
        (["train", "--hyperparams", '{"replay_buffer_kwargs": {"priority_weight": 2}}'], 2, "priority_weight"),
        (["train", "--hyperparams", '{"replay_buffer_kwargs": {"drop_fraction": 1}}'], 2, "drop_fraction"),
        (
            ["train", "--env", "KukaReachGoal-v0", "--her", "--hyperparams", HER_KWARGS.format('"n_sampled_goal": -1')],
            2,
            "n_sampled_goal",
        ),
        (
            [
                "train",
                "--env",
                "KukaReachGoal-v0",
                "--her",
                "--hyperparams",
                HER_KWARGS.format('"goal_selection_strategy": "x"'),
            ],
            2,
            "goal_selection_strategy",
        ),
        (["train", "--variant", "hybrid", "--hyperparams", HYBRID.format('"preset": "nope"')], 2, "preset"),
        (["train", "--variant", "hybrid", "--hyperparams", HYBRID.format('"bogus": 1')], 2, "bogus"),
        (["train", "--gym-packages", "os", "--env", "Foo-v0"], 2, "Foo"),
        (["tune", "--env", "Pendulum-v1"], 2, "distance"),
        (["tune", "--variant", "original"], 2, "variant"),
        (["tune", "--seeds-per-trial", "0"], 2, "--seeds-per-trial"),
        (["hyperparams", "--algo", "nope"], 2, "nope"),
        (["train", "--variant", "original", "--buffer", "ranked"], 2, "give the variant or the axes"),
        (["train", "--reward", "shaped"], 2, "--reward"),
        (["train", "--conf-file", "missing.yml"], 2, "missing.yml"),
        (["train", "--conf-file", "broken.zip"], 2, "not valid YAML"),
        (
            ["train", "--env", "Pendulum-v1", "--conf-file", str(TUNED)],
            2,
            "no entry for Pendulum-v1; it has: KukaReach-v0",
        ),
        (["train", "--conf-file", str(TUNED)], 2, "which trains on the native reward"),  # its reward needs a variant
        (["train", "--resume", "--conf-file", str(TUNED), "--variant", "potential"], 2, "resume continues"),
        # Issue #41's sweep: values dropped without a word, tracebacks, messages that did not say what is wrong.
        (["train", "--output-dir", ""], 2, "--output-dir"),
        (["evaluate", "run/model.zip", "--gif", ""], 2, "--gif"),
        (["evaluate", "run/model.zip", "--gif", "g.txt"], 2, "must end in .gif"),
        (["evaluate", "emptydir"], 2, "holds no model.zip"),
        (["train", "--hyperparams", '{"normalize": {"norm_ob": true}}'], 2, "norm_ob not taken by VecNormalize"),
        (["train", "--hyperparams", '{"normalize": 3}'], 2, "normalize must be true, false or VecNormalize's"),
        (["evaluate", "run/model.zip", "--plot", "p.txt"], 2, "--plot: p.txt must end in .png"),
        (["evaluate", "run/model.zip", "--json", "missing/e.json"], 2, "--json: folder missing does not exist"),
        (["evaluate", "run/model.zip", "--json", "empty.yml"], 2, "--json: empty.yml must end in .json"),
        (["evaluate", "run/model.zip", "--plot", "run/model.zip"], 2, "must end in .png"),
        (["train", "--timesteps", "99999999999999999999"], 2, "--timesteps"),
        (["train", "--n-envs", "1000"], 2, "--n-envs"),
        (["train", "--threads", "1000"], 2, "--threads"),
        (["train", "--seed", "99999999999"], 2, "--seed"),
        (["tune", "--timesteps", "99999999999999999999"], 2, "--timesteps"),
        (["tune", "--sampler-seed", "-1"], 2, "--sampler-seed"),
        (["tune", "--grace-period", "10", "--heartbeat-interval", "30"], 2, "--grace-period"),
        (["tune", "--sweep", "--sampler", "random"], 2, "--sampler random"),
        (["tune", "--storage", "sqlite://"], 2, "in-memory"),
        (["tune", "--storage", "sqlite:///:memory:"], 2, "in-memory"),
        (["tune", "--hyperparams", '{"gamma": 0.5}'], 2, "gamma: the study samples it"),
        (["tune", "--hyperparams", '{"replay_buffer_kwargs": {"drop_fraction": 0.2}}'], 2, "drop_fraction"),
        (["tune", "--sweep", "--hyperparams", HYBRID.format('"sparse_reward": 5')], 2, "sparse_reward"),
        (["tune", "--hyperparams", '{"batch_size": 0}'], 2, "batch_size"),
        (["tune", "--hyperparams", '{"n_envs": 4}'], 2, "n_envs"),
        (["train", "--hyperparams", '{"learning_rate": 0}'], 2, "learning_rate"),
        (["train", "--hyperparams", '{"learning_rate": 1e10}'], 2, "learning_rate"),
        (["train", "--hyperparams", '{"learning_rate": "lin_50"}'], 2, "lin_50"),
        (["train", "--hyperparams", '{"learning_rate": Infinity}'], 2, "learning_rate must be a finite number"),
        (["train", "--hyperparams", '{"noise_std": NaN}'], 2, "noise_std must be a finite number"),
        (["train", "--conf-file", "inf.yml"], 2, "gamma must be a finite number"),
        (
            ["train", "--variant", "hybrid", "--hyperparams", HYBRID.format('"sparse_reward": NaN')],
            2,
            "sparse_reward must be a finite number",
        ),
        (["train", "--hyperparams", '{"policy_kwargs": "dict(net_arch=[16], activation_fn=nn.Bogus)"}'], 2, "Bogus"),
        (["train", "--hyperparams", '{"policy_kwargs": {"activation_fn": "nn.Linear2"}}'], 2, "activation_fn"),
        (["train", "--hyperparams", '{"policy_kwargs": "dict(net_arch=[16]"}'], 2, "dict(...)"),
        (["train", "--hyperparams", '{"policy": "MultiInputPolicy"}'], 2, "MultiInputPolicy needs a Dict"),
        (["train", "--env", "CartPole-v1"], 2, "continuous (Box) action space"),
        (["train", "--variant", "ranked", "--buffer", "sb3"], 2, "would be variant original"),
        (["train", "--conf-file", "scalar.yml"], 2, "not a mapping"),
        (["train", "--conf-file", "empty.yml"], 2, "is empty"),
        (["train", "--conf-file", "list.yml"], 2, "holds a list"),
        (
            ["train", "--env", "KukaReachGoal-v0", "--her", "--hyperparams", '{"learning_starts": 10}'],
            2,
            "learning_starts must be >=",
        ),
        (["train", "--env", "KukaReachGoal-v0", "--hyperparams", '{"learning_starts": 10}'], 2, "learning_starts"),
    ],
)
def test_bad_arguments_end_in_one_line_and_leave_nothing_behind(tmp_path, monkeypatch, capsys, args, status, names):
    (tmp_path / "broken.zip").write_bytes(b"PK\x03\x04 not a model")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.zip").write_bytes((tmp_path / "broken.zip").read_bytes())
    (tmp_path / "emptydir").mkdir()
    (tmp_path / "scalar.yml").write_text("KukaReach-v0: 3\n")
    (tmp_path / "empty.yml").write_text("")
    (tmp_path / "list.yml").write_text("- KukaReach-v0\n")
    (tmp_path / "inf.yml").write_text("KukaReach-v0: {n_timesteps: 100, gamma: .inf}\n")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    monkeypatch.chdir(tmp_path)  # in-process: the command's own code, without a Python start per case
    try:
        main([*args, "--no-progress-bar"] if args[0] == "train" else args)
        code = 0
    except SystemExit as error:
        code = error.code
    err = capsys.readouterr().err
    assert code == status, err
    assert len(err.strip().splitlines()) == 1 and names in err, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_output_dir_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "taken").write_text("")
    code, _, err = cli("train", "--output-dir", str(tmp_path / "taken"), *FAST)
    assert code == 2 and "is a file" in err and len(err.strip().splitlines()) == 1


def test_training_prints_no_pybullet_banner(tmp_path):
    code, out, err = cli("train", "--output-dir", str(tmp_path / "run"), *FAST)
    assert code == 0, err
    assert "argv[0]" not in out + err and "pybullet build time" not in out + err


def test_help_shows_defaults_and_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert all(command in text for command in ("train", "evaluate", "tune")) and "``" not in text
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    assert "(default: 5000)" in text and "(default: KukaReach-v0)" in text
    code, out, _ = cli("--version")
    assert code == 0 and out.startswith("sb3-hybrid-ddpg ")


@pytest.mark.parametrize(
    ("env_id", "extra", "expected"),
    [
        # The entry of KukaReachGoal-v0 is HER's: a ranked variant ranks its episodes.
        ("KukaReachGoal-v0", ["--variant", "ranked"], "EpisodeRankedHerReplayBuffer"),
        ("KukaReachGoal-v0", ["--variant", "hybrid", "--her"], "HerReplayBuffer"),
        ("PandaReach-v3", ["--variant", "original", "--her", "--gym-packages", "panda_gym"], "HerReplayBuffer"),
        (
            "PandaReach-v3",
            ["--variant", "ranked", "--her", "--gym-packages", "panda_gym"],
            "EpisodeRankedHerReplayBuffer",
        ),
        ("PandaReach-v3", ["--variant", "potential", "--gym-packages", "panda_gym"], "RewardRankedDictReplayBuffer"),
    ],
)
def test_train_and_evaluate_any_registered_env(tmp_path, env_id, extra, expected):
    if "panda_gym" in extra:
        pytest.importorskip("panda_gym")
    out = tmp_path / "run"
    hyperparams = {**TINY, "env_kwargs": {}} if env_id.startswith("Panda") else TINY
    code, stdout, err = cli(
        "train", "--env", env_id, "--output-dir", str(out), *FAST[:-1], json.dumps(hyperparams), *extra
    )
    assert code == 0, err
    run = strict_json(out / "run.json")
    assert run["env_id"] == env_id and run["hyperparams"]["policy"] in ("MlpPolicy", "MultiInputPolicy")
    assert run["buffer"]["class"].split(".")[-1] == expected
    assert "success rate" in stdout
    assert run["gym_packages"] == (["panda_gym"] if "panda_gym" in extra else [])
    # evaluate imports the recorded packages itself (it failed on a panda-gym model, blaming the model file).
    code, stdout, err = cli("evaluate", str(out / "model.zip"), "--episodes", "2")
    assert code == 0 and "success rate" in stdout, err


def test_evaluate_reports_returns_on_an_env_without_success(tmp_path):
    model = DDPG("MlpPolicy", "Pendulum-v1", seed=0)
    result = evaluate(model, "Pendulum-v1", n_episodes=2, env_kwargs={"max_episode_steps": 10})
    assert set(result) == {"episodes", "mean_return", "std_return", "mean_episode_length"}
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate(model, "Pendulum-v1", n_episodes=0)


def _wait_for(predicate, process, timeout=120.0, poll=0.02):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        assert process.poll() is None, process.stderr.read() if process.stderr else ""
        time.sleep(poll)
    raise AssertionError("timed out")


def _train_command(out, hyperparams, *extra):
    return [sys.executable, "-m", "sb3_hybrid_ddpg", "train", "--output-dir", str(out), "--no-progress-bar",
            "--eval-episodes", "1", "--hyperparams", json.dumps(hyperparams), *extra]  # fmt: skip


def _checkpoints(out):
    return sorted(int(p.name.removeprefix("step_")) for p in (out / "checkpoints").glob("step_*"))


@pytest.mark.parametrize("moment", ["between", "while_writing"])
def test_sigkill_at_any_moment_then_resume_reaches_the_same_total(tmp_path, moment):
    """kill -9 mid-run (or mid-checkpoint-write), resume: the step count, episode log and buffer come back whole."""
    out = tmp_path / "run"
    # A large buffer makes each checkpoint write long enough to be caught half-written.
    command = _train_command(out, {**TINY, "buffer_size": 300_000}, "--checkpoint-every", "200")
    process = subprocess.Popen([*command, "--timesteps", "100000"], stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: len(_checkpoints(out)) >= 1 and _checkpoints(out)[0] >= 400, process)
        if moment == "while_writing":
            _wait_for(lambda: any((out / "checkpoints").glob(".step_*.partial")), process, poll=0.001)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        process.kill()
    last = _checkpoints(out)[-1]
    total = last + 300
    done = subprocess.run(
        [*command, "--timesteps", str(total), "--resume", "--save-replay-buffer"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"at {last} steps, 300 to go" in done.stdout
    model = DDPG.load(out / "model.zip")
    assert model.num_timesteps == total
    model.load_replay_buffer(out / "replay_buffer.pkl")
    assert model.replay_buffer.size() == total  # every transition once: none lost, none doubled
    episodes = strict_json(out / "episodes.json")
    steps = [e["timesteps"] for e in episodes]
    assert steps == sorted(steps) and steps[-1] <= total and len(episodes) == len(load_results(str(out)))
    assert not (out / "checkpoints").exists()
    # Times continue across the resume, in file order (load_results sorts by t: restarted times interleaved).
    monitor_times = [float(line.split(",")[2]) for line in (out / "0.monitor.csv").read_text().splitlines()[2:]]
    assert monitor_times == sorted(monitor_times)
    with open(out / "progress.csv", newline="") as file:
        elapsed = [float(r["time/time_elapsed"]) for r in csv.DictReader(file) if r["time/time_elapsed"]]
    assert elapsed == sorted(elapsed)


def test_ctrl_c_saves_a_checkpoint_that_resume_continues(tmp_path):
    out = tmp_path / "run"
    command = _train_command(out, TINY)
    process = subprocess.Popen(
        [*command, "--timesteps", "100000"],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    _wait_for(lambda: (out / "progress.csv").is_file() and (out / "progress.csv").stat().st_size > 0, process)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "--resume" in err
    interrupted_at = _checkpoints(out)[-1]
    assert interrupted_at > 0
    done = subprocess.run(
        [*command, "--timesteps", str(interrupted_at + 150), "--resume"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"at {interrupted_at} steps, 150 to go" in done.stdout
    assert DDPG.load(out / "model.zip").num_timesteps == interrupted_at + 150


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
    kind = {"RewardRankedReplayBuffer": "ranked", "PrioritizedReplayBuffer": "per"}
    assert kind.get(type(model.replay_buffer).__name__, "sb3") == VARIANTS[variant]["buffer"]
    assert hp["policy_kwargs"] == {"net_arch": [16]}  # SB3 writes into policy_kwargs: the entry stays as given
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
    assert batched.keys() == one_by_one.keys()
    unknown = [k for k, v in one_by_one.items() if v is None]  # no time to reach where nothing reached
    assert all(batched[k] is None for k in unknown)
    numbers = {k: v for k, v in one_by_one.items() if v is not None}
    assert {k: batched[k] for k in numbers} == pytest.approx(numbers, rel=1e-5)
    other_seeds = evaluate(model, env_id, n_episodes=5, env_kwargs=limit, seed=0)
    assert other_seeds["mean_final_distance"] != pytest.approx(one_by_one["mean_final_distance"], rel=1e-5)


def test_wilson_interval():
    low, high = wilson_interval(50, 100)
    assert low == pytest.approx(0.404, abs=1e-3) and high == pytest.approx(0.596, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_rl_zoo3_plot_scripts_read_a_run_in_the_default_folder(tmp_path):
    pytest.importorskip("seaborn")
    code, _, err = cli("train", *FAST, cwd=tmp_path)
    assert code == 0, err
    assert (tmp_path / "runs" / "ddpg" / "KukaReach-v0_ranked_seed0" / "model.zip").is_file()
    # rl-zoo3's script as its users run it, with plt.show() replaced by a print of the plotted curves.
    script = (
        "import runpy, sys, matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot as plt;"
        "plt.show = lambda: None;"
        "sys.argv = ['plot_train', '-a', 'ddpg', '-e', 'KukaReach-v0', '-f', 'runs', '-w', '2'];"
        "runpy.run_module('rl_zoo3.plots.plot_train', run_name='__main__');"
        "print([line.get_label() for line in plt.gca().get_lines()])"
    )
    plot = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, check=False)
    assert plot.returncode == 0, plot.stderr[-2000:]
    assert "KukaReach-v0_ranked_seed0" in plot.stdout


def test_rl_zoo3_linear_schedule_strings_set_the_learning_rate():
    env = make_env("KukaReach-v0", "ranked", seed=0)
    model = build_model("ddpg", env, "ranked", {**load_hyperparams("ddpg"), "learning_rate": "lin_0.001"}, seed=0)
    assert model.lr_schedule(1.0) == pytest.approx(1e-3) and model.lr_schedule(0.5) == pytest.approx(5e-4)
    with pytest.raises(ValueError, match="learning_rate"):
        build_model("ddpg", env, "ranked", {**load_hyperparams("ddpg"), "learning_rate": "exp_0.001"}, seed=0)
    env.close()


def test_overwrite_never_touches_a_folder_that_is_not_a_run_of_ours(tmp_path):
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "t.txt").write_text("x")
    # The repro of issue #22: the env is checked after the folder was deleted.
    code, _, err = cli("train", "--overwrite", "--output-dir", str(precious), "--env", "NoSuchEnv-v0", *FAST)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "NoSuchEnv" in err  # the id first, now
    assert (precious / "t.txt").read_text() == "x" and sorted(precious.iterdir()) == [precious / "t.txt"]
    code, _, err = cli("train", "--overwrite", "--output-dir", str(precious), *FAST)
    assert code == 1 and len(err.strip().splitlines()) == 1 and "overwrite refused" in err
    assert (precious / "t.txt").read_text() == "x" and sorted(precious.iterdir()) == [precious / "t.txt"]
    # A run folder with a file of the user's in it is refused too, and the file named.
    run = tmp_path / "run"
    main(["train", "--output-dir", str(run), *FAST])
    (run / "notes.txt").write_text("mine")
    before = sorted(p.relative_to(run) for p in run.rglob("*"))
    code, _, err = cli("train", "--overwrite", "--output-dir", str(run), *FAST)
    assert code == 1 and "notes.txt" in err
    assert sorted(p.relative_to(run) for p in run.rglob("*")) == before


def test_overwrite_restores_the_old_run_when_the_new_one_cannot_start(tmp_path):
    run = tmp_path / "run"
    main(["train", "--output-dir", str(run), *FAST])
    files = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    code, _, err = cli("train", "--overwrite", "--output-dir", str(run), "--env", "NoSuchEnv-v0", *FAST)
    assert code == 2 and "NoSuchEnv" in err
    assert {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()} == files
    code, _, err = cli("train", "--overwrite", "--resume", "--output-dir", str(run), *FAST)
    assert code == 2 and "exclude each other" in err


def test_an_interrupt_in_the_final_evaluation_leaves_a_run_that_resume_finishes(tmp_path, monkeypatch, capsys):
    from sb3_hybrid_ddpg import learning

    run = tmp_path / "run"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    # checkpoint_every above the run's length: before the fix no checkpoint existed to resume from.
    monkeypatch.setattr(learning, "evaluate", interrupted)
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--output-dir", str(run), "--checkpoint-every", "100000", *FAST])
    assert stopped.value.code == 130 and "--resume" in capsys.readouterr().err
    monkeypatch.undo()
    # Options that differ from the run's are refused, naming them (they were ignored without a word).
    for extra, name in ((["--seed", "5"], "seed=5"), (["--eval-episodes", "3"], "eval_episodes=3")):
        with pytest.raises(SystemExit) as stopped:
            main(["train", "--output-dir", str(run), "--resume", *extra])
        assert stopped.value.code == 2 and name in capsys.readouterr().err
    main(["train", "--output-dir", str(run), "--resume", "--no-progress-bar"])
    assert strict_json(run / "run.json")["status"] == "finished" and (run / "eval.json").is_file()
    assert strict_json(run / "run.json")["trained_timesteps"] == 300
    assert strict_json(run / "eval.json")["episodes"] == 2  # the run's own --eval-episodes, not the default


def test_a_command_that_needs_an_extra_names_it(monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "optuna" else real(name))
    with pytest.raises(SystemExit) as stopped:
        main(["tune", "--n-trials", "1"])
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and "pip install 'sb3-hybrid-ddpg[tune]'" in err and "optuna" in err


def test_hyperparams_prints_the_installed_yaml(capsys):
    main(["hyperparams"])
    folder = Path(capsys.readouterr().out.strip())
    assert {"ddpg.yml", "td3.yml", "sac.yml", "tqc.yml"} <= {p.name for p in folder.glob("*.yml")}
    main(["hyperparams", "--algo", "tqc"])
    assert Path(capsys.readouterr().out.strip()) == folder / "tqc.yml"
    with pytest.raises(SystemExit) as stopped:
        main(["hyperparams", "--algo", "ppo"])
    assert stopped.value.code == 2 and "ppo" in capsys.readouterr().err


def test_the_potential_shaping_discounts_with_the_algorithms_gamma(tmp_path):
    out = tmp_path / "run"
    hyperparams = json.dumps({**TINY, "gamma": 0.9})
    main(["train", "--variant", "potential", "--output-dir", str(out), *FAST[:-1], hyperparams])
    run = strict_json(out / "run.json")
    assert run["reward"]["gamma"] == 0.9 and run["hyperparams"]["gamma"] == 0.9


def test_buffer_keys_a_user_passes_are_used(tmp_path):
    out = tmp_path / "run"
    hyperparams = json.dumps(
        {**TINY, "replay_buffer_kwargs": {"priority_weight": 0.3, "handle_timeout_termination": False}}
    )
    main(["train", "--output-dir", str(out), *FAST[:-1], hyperparams])
    assert strict_json(out / "run.json")["buffer"]["kwargs"]["priority_weight"] == 0.3


def test_the_learning_curve_has_a_point_per_episode_for_short_runs():
    from sb3_hybrid_ddpg.plots import trailing_mean

    np.testing.assert_allclose(trailing_mean(np.array([1.0, 0.0, 1.0, 1.0]), 20), [1.0, 0.5, 2 / 3, 0.75])
    np.testing.assert_allclose(trailing_mean(np.array([0.0, 1.0, 1.0]), 2), [0.0, 0.5, 1.0])


def test_a_run_shorter_than_learning_starts_says_so(tmp_path, capsys):
    main(["train", "--output-dir", str(tmp_path / "run"), "--timesteps", "40", *FAST[2:]])
    assert "no gradient step" in capsys.readouterr().err


def test_other_packages_pybullet_envs_print_nothing_per_env():
    pytest.importorskip("panda_gym")
    code = (
        "import panda_gym\n"
        "from stable_baselines3 import DDPG\n"
        "from sb3_hybrid_ddpg.evaluation import evaluate\nfrom sb3_hybrid_ddpg.factory import make_env\n"
        "make_env('PandaReach-v3', 'original', n_envs=2).close()\n"
        "model = DDPG('MultiInputPolicy', make_env('PandaReach-v3', 'original'), seed=0)\n"
        "evaluate(model, 'PandaReach-v3', n_episodes=2)\n"
        "print('done')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    # panda-gym connects PyBullet with options it prints from C, once per env: argv[0]=... (three lines each).
    assert "argv[" not in done.stdout and done.stdout.strip().endswith("done")


def test_resume_with_more_timesteps_trains_a_finished_run_further(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), *FAST, "--save-replay-buffer"])
    first = strict_json(out / "episodes.json")
    main(["train", "--output-dir", str(out), *FAST, "--save-replay-buffer", "--resume", "--timesteps", "600"])
    assert "at 300 steps, 300 to go" in capsys.readouterr().out
    run = strict_json(out / "run.json")
    assert run["status"] == "finished" and run["trained_timesteps"] == 600 and run["extended_from"] == [300]
    assert DDPG.load(out / "model.zip").num_timesteps == 600
    episodes = strict_json(out / "episodes.json")
    assert episodes[: len(first)] == first and len(episodes) > len(first)
    # The buffer the run kept came back: it holds every step of both parts.
    model = DDPG.load(out / "model.zip")
    model.load_replay_buffer(out / "replay_buffer.pkl")
    assert model.replay_buffer.size() == 600
    monitor = load_results(str(out))
    assert len(monitor) == len(episodes) and monitor["t"].is_monotonic_increasing
    # A timesteps that does not extend it: refused, naming what would.
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--output-dir", str(out), *FAST, "--resume", "--timesteps", "600"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 1 and "finished run of 600 steps" in err and "--timesteps" in err


def test_an_extension_stopped_before_its_first_checkpoint_resumes_from_the_finished_files(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), *FAST])
    # What an extension leaves if killed before its first checkpoint: run.json says running, the files are the run's.
    run = strict_json(out / "run.json")
    (out / "run.json").write_text(json.dumps({**run, "status": "running", "timesteps": 500, "extended_from": [300]}))
    main(["train", "--output-dir", str(out), *FAST[2:], "--resume"])  # its own timesteps: the extension's
    out_text = capsys.readouterr().out
    assert "at 300 steps, 200 to go" in out_text and "empty one" in out_text
    assert strict_json(out / "run.json")["extended_from"] == [300]
    assert DDPG.load(out / "model.zip").num_timesteps == 500


def test_the_reward_and_buffer_axes_name_each_variant(tmp_path):
    for name, spec in VARIANTS.items():
        reward = next(r for r, shaping in REWARDS.items() if shaping == spec["zone_shaping"])
        assert variant_of(reward, spec["buffer"]) == name == variant_of(reward, spec["buffer"], name)
    assert variant_of(reward="hybrid") == "paper"  # the other axis as in the default variant (ranked)
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), "--reward", "hybrid-potential", "--buffer", "sb3", *FAST])
    run = strict_json(out / "run.json")
    assert run["variant"] == "hybrid_potential" and run["reward"]["zone_shaping"] == "potential"
    assert run["buffer"]["class"] == "stable_baselines3.common.buffers.ReplayBuffer"


def test_a_conf_file_entry_trains_with_its_reward_and_buffer(tmp_path):
    from sb3_hybrid_ddpg.wrappers import PRESETS

    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), "--conf-file", str(TUNED), "--variant", "potential", *FAST])
    run = strict_json(out / "run.json")
    tuned = PRESETS["kuka-tuned"]  # the same trial's constants, rounded to 8 decimals there
    assert all(abs(run["reward"][key] - value) < 1e-7 for key, value in tuned.items()), run["reward"]
    assert abs(run["hyperparams"]["gamma"] - tuned["gamma"]) < 1e-7
    assert run["buffer"]["kwargs"]["priority_weight"] == pytest.approx(0.7129889803826767)


def test_a_run_closes_its_log_files(tmp_path):
    import gc
    import warnings

    from sb3_hybrid_ddpg.runs import train_run

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        train_run(tmp_path / "run", timesteps=60, hyperparams=TINY, eval_episodes=1, verbose=0)
        gc.collect()  # an unclosed progress.csv would warn here, when its logger is collected
    assert not [w for w in caught if issubclass(w.category, ResourceWarning)], [str(w.message) for w in caught]


def test_an_unversioned_env_id_trains_its_latest_version_with_that_versions_entry(tmp_path):
    """Issue #41: `--env KukaReach` made KukaReach-v0 but trained with the `default:` entry."""
    code, _, err = cli("train", "--env", "KukaReach", *FAST, cwd=tmp_path)
    assert code == 0, err
    run = strict_json(tmp_path / "runs" / "ddpg" / "KukaReach-v0_ranked_seed0" / "run.json")
    shipped = load_hyperparams("ddpg", "KukaReach-v0")
    assert run["env_id"] == "KukaReach-v0" and run["hyperparams"]["gamma"] == shipped["gamma"]


def test_run_json_records_what_was_built(tmp_path):
    """Issue #41: the goal env's entry trains with HER without --her; a Dict env gets MultiInputPolicy."""
    out = tmp_path / "run"
    conf = tmp_path / "mine.yml"
    conf.write_text(
        yaml.safe_dump({"KukaReachGoal-v0": {**load_hyperparams("ddpg", "KukaReachGoal-v0"), "policy": "MlpPolicy"}})
    )
    main(["train", "--env", "KukaReachGoal-v0", "--output-dir", str(out), "--conf-file", str(conf), *FAST])
    run = strict_json(out / "run.json")
    assert run["her"] is True and run["buffer"]["class"].endswith("EpisodeRankedHerReplayBuffer")
    assert run["hyperparams"]["policy"] == "MultiInputPolicy"
    assert run["policy_class"] == "stable_baselines3.td3.policies.MultiInputPolicy"
    assert run["conf_file"] == str(conf.resolve())
    code, _, err = cli("train", "--output-dir", str(tmp_path / "flat"), *FAST)
    assert code == 0 and strict_json(tmp_path / "flat" / "run.json")["her"] is False, err


def test_rl_zoo3_string_policy_kwargs_and_list_train_freq_build_what_they_say():
    env = make_env("KukaReach-v0", "original")
    entry = {**TINY, "policy_kwargs": "dict(net_arch=[8, 8], activation_fn=nn.Tanh)", "train_freq": [1, "episode"]}
    model = build_model("ddpg", env, "original", entry)
    assert model.policy_kwargs["activation_fn"] is torch.nn.Tanh
    assert any(isinstance(m, torch.nn.Tanh) for m in model.actor.modules())
    assert model.train_freq.unit.value == "episode" and model.train_freq.frequency == 1
    model = build_model(
        "ddpg", env, "original", {**TINY, "policy_kwargs": {"net_arch": [8], "activation_fn": "nn.ReLU"}}
    )
    assert model.policy_kwargs["activation_fn"] is torch.nn.ReLU
    env.close()


def test_evaluate_names_the_wrong_algo_and_a_missing_env(tmp_path):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), *FAST])
    code, _, err = cli("evaluate", str(out), "--algo", "sac", "--episodes", "1")
    assert code == 2 and "holds a DDPG or TD3 model" in err and len(err.strip().splitlines()) == 1, err
    # A goal-env model without its run.json: "pass --env", not SB3's dump of both observation spaces.
    goal = tmp_path / "goal"
    main(["train", "--env", "KukaReachGoal-v0", "--output-dir", str(goal), *FAST, "--variant", "original"])
    alone = tmp_path / "alone.zip"
    alone.write_bytes((goal / "model.zip").read_bytes())
    code, _, err = cli("evaluate", str(alone), "--episodes", "1")
    assert code == 2 and "pass --env" in err and len(err) < 300, err
    code, stdout, err = cli("evaluate", str(alone), "--episodes", "1", "--env", "KukaReachGoal-v0")
    assert code == 0 and "success rate" in stdout, err


def test_tune_warns_when_no_gradient_step_would_come(tmp_path, capsys):
    storage = f"sqlite:///{tmp_path / 't.db'}"
    hp = json.dumps({**TINY, "learning_starts": 500})
    main(["tune", "--storage", storage, "--n-trials", "1", "--timesteps", "300", "--eval-every", "300",
          "--eval-episodes", "1", "--eval-max-episode-steps", "20", "--hyperparams", hp,
          "--output-dir", str(tmp_path / "out")])  # fmt: skip
    assert "timesteps 300 <= learning_starts 500" in capsys.readouterr().err


def test_evaluate_gif_refuses_an_env_that_cannot_render_before_the_episodes(tmp_path, monkeypatch):
    import gymnasium as gym

    from sb3_hybrid_ddpg.commands.common import UsageError
    from sb3_hybrid_ddpg.commands.evaluate import check_rendering

    def no_gl(*args, **kwargs):
        raise RuntimeError("mujoco: could not initialize OpenGL context (no display)")

    monkeypatch.setattr(gym, "make", no_gl)
    with pytest.raises(UsageError, match="MUJOCO_GL=egl"):
        check_rendering("KukaReach-v0")


@pytest.mark.parametrize(
    "args",
    [["evaluate", "run/model.zip", "--gif", "out/x.gif"], ["tune", "--output-dir", "out/tune", "--storage", "x"]],
)
def test_a_folder_that_cannot_be_written_is_refused_before_the_work(tmp_path, monkeypatch, capsys, args):
    """Issue #41: a read-only --gif or tune --output-dir failed only after the episodes or the study had run. (Root
    writes anywhere, so the denial is simulated.)"""
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.zip").write_bytes(b"PK\x03\x04 not a model")
    (tmp_path / "out").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path).name != "out")
    with pytest.raises(SystemExit) as stopped:
        main(args)
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and "cannot write into out" in err and len(err.strip().splitlines()) == 1, err


def test_evaluation_memory_is_that_of_at_most_batch_envs_whatever_the_episode_count(monkeypatch):
    """Issue #41 (30): docs/training.md says evaluate's memory grows with its side-by-side envs, not its episodes."""
    import gymnasium as gym

    made = []
    real_make = gym.make
    monkeypatch.setattr(gym, "make", lambda *args, **kwargs: made.append(1) or real_make(*args, **kwargs))
    model = DDPG("MlpPolicy", "Pendulum-v1", seed=0)
    made.clear()
    evaluate(model, "Pendulum-v1", n_episodes=30, env_kwargs={"max_episode_steps": 5})
    assert len(made) == 8
    made.clear()
    evaluate(model, "Pendulum-v1", n_episodes=30, env_kwargs={"max_episode_steps": 5}, batch=1)
    assert len(made) == 1


def test_a_mujoco_env_without_a_display_is_refused_naming_mujoco_gl():
    """Issue #41 (17): MuJoCo's OpenGL error came after every test episode had run."""
    pytest.importorskip("gymnasium_robotics")
    code = (
        "import gymnasium as gym, gymnasium_robotics; gym.register_envs(gymnasium_robotics)\n"
        "from sb3_hybrid_ddpg.commands.common import UsageError\n"
        "from sb3_hybrid_ddpg.commands.evaluate import check_rendering\n"
        "try:\n    check_rendering('FetchReach-v4')\nexcept UsageError as error:\n    print(error)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout == "" or "MUJOCO_GL=egl" in done.stdout, done.stdout  # it renders here, or says how to


def test_the_per_buffer_trains_records_and_resumes_prioritized(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", "--output-dir", str(out), "--buffer", "per", *FAST, "--save-replay-buffer"])
    run = strict_json(out / "run.json")
    assert run["variant"] == "per"
    assert run["buffer"]["class"] == "sb3_hybrid_ddpg.prioritized.PrioritizedReplayBuffer"
    main(["train", "--output-dir", str(out), "--buffer", "per", *FAST, "--save-replay-buffer", "--resume",
          "--timesteps", "450"])  # fmt: skip
    assert "at 300 steps, 150 to go" in capsys.readouterr().out  # a stock DDPG would be refused at its first batch
    model = DDPG.load(out / "model.zip")
    model.load_replay_buffer(out / "replay_buffer.pkl")
    buffer = model.replay_buffer
    buffer._flush()
    assert buffer.size() == 450 and len(np.unique(buffer.tree.leaves(np.arange(450)))) > 100
    her = tmp_path / "her"
    main(["train", "--output-dir", str(her), "--env", "KukaReachGoal-v0", "--buffer", "per", "--her", *FAST])
    assert strict_json(her / "run.json")["buffer"]["class"] == "sb3_hybrid_ddpg.prioritized.PrioritizedHerReplayBuffer"
