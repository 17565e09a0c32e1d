"""rl-zoo3 runs the shipped hyperparameters as subprocesses, with a few hundred steps."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sb3_hybrid_ddpg.config import load_hyperparams

pytest.importorskip("rl_zoo3")

ROOT = Path(__file__).resolve().parents[1]
YAML = {
    algo: yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text()) for algo in ("ddpg", "td3", "sac", "tqc")
}
#: The Kuka's entries given to the other arms (YAML aliases), trained once by the last test here.
ALIASES = {"FrankaReach-v0": "KukaReach-v0", "XArm6Reach-v0": "KukaReach-v0"}
ALIASES |= {"FrankaReachGoal-v0": "KukaReachGoal-v0", "XArm6ReachGoal-v0": "KukaReachGoal-v0"}
ENTRIES = [
    (algo, env_id) for algo, entries in YAML.items() for env_id in entries if env_id not in {"default", *ALIASES}
]
SMALL = ["-params", "learning_starts:50", "batch_size:32", "buffer_size:1000", "policy_kwargs:dict(net_arch=[32])"]


def zoo(*args, cwd):
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, check=False)


def train(algo, env_id, folder, n=100, conf_file=None):
    return zoo(
        "rl_zoo3.train",
        "--algo",
        algo,
        "--env",
        env_id,
        "--gym-packages",
        "sb3_hybrid_ddpg",
        "--conf-file",
        str(conf_file or ROOT / "hyperparams" / f"{algo}.yml"),
        "-n",
        str(n),
        "--log-folder",
        "logs",
        "--eval-freq",
        "-1",
        "--seed",
        "0",
        "--env-kwargs",
        "max_episode_steps:25",
        *SMALL,
        cwd=folder,
    )


@pytest.mark.parametrize(("algo", "env_id"), ENTRIES)
def test_every_shipped_entry_trains(algo, env_id, tmp_path):
    result = train(algo, env_id, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (tmp_path / "logs" / algo / f"{env_id}_1" / f"{env_id}.zip").is_file()
    config = (tmp_path / "logs" / algo / f"{env_id}_1" / env_id / "config.yml").read_text()
    assert ("RewardRankedReplayBuffer" in config) == (env_id == "KukaReach-v0")


def test_the_tuned_hybrid_entry_is_the_studys_output_and_trains(tmp_path):
    """ddpg.yml's entries train on the native reward (the measured best); the tuned hybrid reward is its own file."""
    assert "env_wrapper" not in yaml.safe_load((ROOT / "hyperparams" / "ddpg.yml").read_text())["KukaReach-v0"]
    shipped = ROOT / "hyperparams" / "ddpg_kuka_tuned.yml"
    study = ROOT / "benchmarks" / "results" / "tune_study" / "random" / "best_ddpg.yml"
    assert yaml.safe_load(shipped.read_text()) == yaml.safe_load(study.read_text())  # a copy, never edited by hand
    result = train("ddpg", "KukaReach-v0", tmp_path, conf_file=shipped)
    assert result.returncode == 0, result.stderr[-3000:]
    config = (tmp_path / "logs" / "ddpg" / "KukaReach-v0_1" / "KukaReach-v0" / "config.yml").read_text()
    assert "HybridRewardWrapper" in config and "RewardRankedReplayBuffer" in config


def test_train_enjoy_record_video_plot(tmp_path):
    assert train("ddpg", "KukaReach-v0", tmp_path, n=300).returncode == 0
    monitor = (tmp_path / "logs" / "ddpg" / "KukaReach-v0_1" / "0.monitor.csv").read_text()
    assert "is_success" in monitor.splitlines()[1]
    args = ["--algo", "ddpg", "--env", "KukaReach-v0", "-f", "logs", "-y", "success", "-w", "2"]
    plot = zoo("sb3_hybrid_ddpg.zoo", "plot_train", "--output", "curve.png", *args, cwd=tmp_path)
    assert plot.returncode == 0, plot.stderr[-3000:]
    assert (tmp_path / "curve.png").stat().st_size > 5000
    enjoy = zoo(
        "rl_zoo3.enjoy",
        "--algo",
        "ddpg",
        "--env",
        "KukaReach-v0",
        "--gym-packages",
        "sb3_hybrid_ddpg",
        "-f",
        "logs",
        "-n",
        "50",
        "--no-render",
        cwd=tmp_path,
    )
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    video = zoo(
        "sb3_hybrid_ddpg.zoo",
        "record_video",
        "--algo",
        "ddpg",
        "--env",
        "KukaReach-v0",
        "-f",
        "logs",
        "-n",
        "20",
        "-o",
        "videos",
        cwd=tmp_path,
    )
    assert video.returncode == 0, video.stderr[-3000:]
    (mp4,) = (tmp_path / "videos").glob("*.mp4")
    assert mp4.stat().st_size > 1000


def test_replay_buffer_class_string_resolves_in_rl_zoo3s_namespace():
    from rl_zoo3 import exp_manager

    from sb3_hybrid_ddpg import RewardRankedReplayBuffer

    entry = yaml.safe_load((ROOT / "hyperparams" / "ddpg.yml").read_text())["KukaReach-v0"]
    assert eval(entry["replay_buffer_class"], vars(exp_manager)) is RewardRankedReplayBuffer
    with pytest.raises(NameError):
        eval("sb3_hybrid_ddpg.buffers.RewardRankedReplayBuffer", vars(exp_manager))


@pytest.mark.parametrize("script", [["rl_zoo3.train"], ["sb3_hybrid_ddpg.zoo", "tune_reward"]])
def test_rl_zoo3_optimize_runs_on_the_shipped_entry(tmp_path, script):
    result = zoo(
        *script,
        "--algo",
        "ddpg",
        "--env",
        "KukaReach-v0",
        "--gym-packages",
        "sb3_hybrid_ddpg",
        "--conf-file",
        str(ROOT / "hyperparams" / "ddpg.yml"),
        "-optimize",
        "--n-trials",
        "1",
        "--n-jobs",
        "1",
        "-n",
        "100",
        "--sampler",
        "random",
        "--pruner",
        "none",
        "--eval-episodes",
        "1",
        "--n-evaluations",
        "1",
        "--env-kwargs",
        "max_episode_steps:25",
        "-params",
        "learning_starts:50",
        "--log-folder",
        "logs",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    (report,) = (tmp_path / "logs" / "ddpg").glob("report_KukaReach-v0_1-trials-100-random-none_*.csv")
    columns = report.read_text().splitlines()[0].split(",")
    assert "params_learning_rate" in columns  # rl-zoo3's own sampler
    # tune_reward also samples the reward constants, in the same trial
    assert ("params_sparse_reward" in columns) == (script[-1] == "tune_reward")


def test_tune_reward_shapes_with_the_gamma_the_trial_trains_with(monkeypatch):
    import optuna
    from rl_zoo3 import exp_manager

    from sb3_hybrid_ddpg import zoo as shim

    sampler = exp_manager.HYPERPARAMS_SAMPLER["ddpg"]
    seen = {}

    def zoo_objective(self, trial):  # rl-zoo3's order: sample (gamma among them), then build the training env
        seen["sampled"] = exp_manager.HYPERPARAMS_SAMPLER[self.algo](trial, 7, 1, {"using_her_replay_buffer": False})
        seen["shaping"] = self.shaping_gamma()
        return 0.0

    monkeypatch.setattr(exp_manager.ExperimentManager, "objective", zoo_objective)
    manager = object.__new__(shim.RewardTuningExperimentManager)
    manager.algo, manager._hyperparams = "ddpg", {"gamma": 0.5}
    manager.objective(optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask())
    assert seen["shaping"] == seen["sampled"]["gamma"] != 0.5
    assert exp_manager.HYPERPARAMS_SAMPLER["ddpg"] is sampler  # rl-zoo3's sampler back in place


def test_the_hold_entry_is_the_robustness_studys_method_and_trains(tmp_path):
    """hyperparams/ddpg_kuka_hold.yml is what the robustness study trains as HOLD_METHOD (issue #44), and rl-zoo3
    trains it with its normalisation (vecnormalize.pkl beside the model, as export reads it)."""
    sys.path[:0] = [str(ROOT / "benchmarks" / "pages"), str(ROOT / "benchmarks")]
    import jobs
    import robustness_page

    from sb3_hybrid_ddpg.config import reward_kwargs_of, zoo_dict

    shipped = ROOT / "hyperparams" / "ddpg_kuka_hold.yml"
    entry = yaml.safe_load(shipped.read_text())["KukaReach-v0"]
    job = jobs.job("KukaReach-v0", robustness_page.HOLD_METHOD, 0)
    algo, variant, env_id, hp, env_kwargs, reward_kwargs = (
        job[k] for k in ("algo", "variant", "env_id", "hyperparams", "env_kwargs", "reward_kwargs")
    )
    assert (algo, variant, env_id) == ("ddpg", "paper", "KukaReach-v0")
    assert entry["env_kwargs"] == env_kwargs and reward_kwargs_of(entry) == reward_kwargs
    assert zoo_dict(entry["normalize"]) == zoo_dict(hp["normalize"]) == {"norm_obs": True, "norm_reward": False}
    assert zoo_dict(entry["replay_buffer_kwargs"]) == zoo_dict(hp["replay_buffer_kwargs"])
    rest = {"env_kwargs", "env_wrapper", "normalize", "replay_buffer_kwargs"}
    assert {k: v for k, v in entry.items() if k not in rest} == {k: v for k, v in hp.items() if k not in rest}
    result = train("ddpg", "KukaReach-v0", tmp_path, n=200, conf_file=shipped)
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "logs" / "ddpg" / "KukaReach-v0_1"
    assert (run / "KukaReach-v0" / "vecnormalize.pkl").is_file()
    assert "HybridRewardWrapper" in (run / "KukaReach-v0" / "config.yml").read_text()


def test_other_arms_take_the_kukas_entries_and_rl_zoo3_trains_one(tmp_path):
    for env_id, kuka in ALIASES.items():
        assert YAML["ddpg"][env_id] == YAML["ddpg"][kuka]
        assert load_hyperparams("ddpg", env_id) == load_hyperparams("ddpg", kuka)
    result = train("ddpg", "XArm6Reach-v0", tmp_path)  # six joints: the action space follows the arm
    assert result.returncode == 0, result.stderr[-3000:]
    assert "RewardRankedReplayBuffer" in (tmp_path / "logs/ddpg/XArm6Reach-v0_1/XArm6Reach-v0/config.yml").read_text()


def test_the_per_entry_is_the_shipped_entry_with_per_and_both_routes_train_it(tmp_path):
    from sb3_hybrid_ddpg.cli import main

    conf = ROOT / "hyperparams" / "ddpg_kuka_per.yml"
    entry = yaml.safe_load(conf.read_text())["KukaReach-v0"]
    shipped = load_hyperparams("ddpg", "KukaReach-v0")
    buffer_keys = {"replay_buffer_class", "replay_buffer_kwargs", "callback"}
    assert {k: v for k, v in entry.items() if k not in buffer_keys} == {
        k: v for k, v in shipped.items() if k not in buffer_keys
    }
    result = train("ddpg", "KukaReach-v0", tmp_path, conf_file=conf)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "PrioritizedReplayBuffer" in (tmp_path / "logs/ddpg/KukaReach-v0_1/KukaReach-v0/config.yml").read_text()
    without = {k: v for k, v in entry.items() if k != "callback"}  # stock DDPG: refused at its first batch
    (tmp_path / "stock").mkdir()
    (tmp_path / "stock.yml").write_text(yaml.safe_dump({"KukaReach-v0": without}))
    refused = train("ddpg", "KukaReach-v0", tmp_path / "stock", conf_file=tmp_path / "stock.yml")
    assert refused.returncode != 0 and "DDPG ignores PrioritizedReplayBuffer" in refused.stderr
    # This package's train takes the callback with --buffer per (its run is prioritized anyway), and names it without.
    fast = [
        "--timesteps",
        "300",
        "--eval-episodes",
        "1",
        "--no-progress-bar",
        "--hyperparams",
        '{"learning_starts": 50}',
    ]
    main(["train", "--conf-file", str(conf), "--buffer", "per", "--output-dir", str(tmp_path / "run"), *fast])
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--conf-file", str(conf), "--output-dir", str(tmp_path / "ranked"), *fast])
    assert exit_info.value.code == 2
