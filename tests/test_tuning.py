import json
import os
import signal
import subprocess
import sys
import time

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from sb3_hybrid_ddpg import tuning
from sb3_hybrid_ddpg.trials import SWEEP_VALUES, TuneConfig, prune_after
from sb3_hybrid_ddpg.tuning import plot_sweep, run_study, write_best

TINY = {
    "learning_starts": 30,
    "batch_size": 16,
    "buffer_size": 500,
    "policy_kwargs": {"net_arch": [16]},
    "env_kwargs": {"max_episode_steps": 25},
}
CONFIG = TuneConfig(timesteps=100, eval_every=50, eval_episodes=2, eval_max_episode_steps=20, hyperparams=TINY)


def tune_command(storage, n_trials, *extra, timesteps=100):
    return [
        sys.executable,
        "-m",
        "sb3_hybrid_ddpg",
        "tune",
        "--storage",
        storage,
        "--n-trials",
        str(n_trials),
        "--timesteps",
        str(timesteps),
        "--eval-every",
        "50",
        "--eval-episodes",
        "2",
        "--eval-max-episode-steps",
        "20",
        "--hyperparams",
        json.dumps(TINY),
        *extra,
    ]


def wait_until(storage, predicate, timeout=200):
    """Poll the study until ``predicate(study)`` holds."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        time.sleep(1)
        try:
            study = optuna.load_study(study_name="kuka-reach", storage=storage)
        except KeyError:
            continue
        if predicate(study):
            return
    raise TimeoutError("the study did not get there in time")


def finished(study):
    return [t for t in study.trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]


def test_two_trial_study_end_to_end_writes_best_json_and_yaml(tmp_path):
    study = run_study(CONFIG, 2, f"sqlite:///{tmp_path / 'tune.db'}", "s")
    assert len(finished(study)) == 2
    assert [t.user_attrs["seed"] for t in study.trials] == [0, 1]
    assert all("success_rate" in t.user_attrs for t in finished(study))
    json_path, yaml_path = write_best(study, CONFIG, tmp_path)
    best = json.loads(json_path.read_text())
    assert best["number"] == study.best_trial.number
    entry = yaml.safe_load(yaml_path.read_text())["KukaReach-v0"]
    reward = entry["env_wrapper"][0]["sb3_hybrid_ddpg.wrappers.HybridRewardWrapper"]
    assert reward["zone_shaping"] == "paper"
    assert reward["sparse_reward"] == pytest.approx(study.best_params["sparse_reward"])
    assert entry["replay_buffer_kwargs"]["priority_weight"] == pytest.approx(study.best_params["priority_weight"])


def test_a_failing_trial_is_recorded_and_the_study_goes_on(tmp_path, monkeypatch):
    from sb3_hybrid_ddpg import runs

    real_build = runs.build_model  # a trial trains through runs.train_run
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("simulated NaN loss")
        return real_build(*args, **kwargs)

    monkeypatch.setattr(runs, "build_model", flaky)
    study = run_study(CONFIG, 2, f"sqlite:///{tmp_path / 'tune.db'}", "s")
    states = [t.state for t in study.trials]
    assert states.count(TrialState.FAIL) == 1 and len(finished(study)) == 2


@pytest.mark.parametrize("when", ["training", "after training"])
def test_a_stop_signal_lands_at_a_training_step_or_between_trials(tmp_path, monkeypatch, when):
    """The handler hands the stop over (cli._stop, StopAtStep) instead of raising inside Optuna's bookkeeping: in
    training the trial fails and its parameters are queued again; after its training the trial finishes, none is
    queued, and the study stops before asking for another."""
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_hybrid_ddpg import runs
    from sb3_hybrid_ddpg.callbacks import StopAtStep

    class Signal(BaseCallback):  # what cli._stop does when the signal comes
        def _on_step(self):
            if self.num_timesteps == 40:
                assert StopAtStep.hand_over(KeyboardInterrupt())
            return True

    real = runs.train_run  # what a trial trains with (trials._train_seed imports it at each seed)

    def train_run(*args, callbacks, **kwargs):
        if when == "training":
            return real(*args, callbacks=[*callbacks, Signal()], **kwargs)
        result = real(*args, callbacks=callbacks, **kwargs)
        assert StopAtStep.hand_over(KeyboardInterrupt())  # the run has ended: the trial is scored
        return result

    monkeypatch.setattr(runs, "train_run", train_run)
    storage = f"sqlite:///{tmp_path / 'tune.db'}"
    with pytest.raises(KeyboardInterrupt):
        run_study(CONFIG, 3, storage, "s")
    trials = optuna.load_study(study_name="s", storage=storage).trials
    if when == "training":  # failed, and its parameters queued for the rerun
        assert [t.state for t in trials] == [TrialState.FAIL, TrialState.WAITING]
        assert trials[1].system_attrs["fixed_params"] == trials[0].params and trials[0].params
    else:
        assert [t.state for t in trials] == [TrialState.COMPLETE]
    assert not StopAtStep.pending()


def test_bad_variant_for_tuning():
    with pytest.raises(ValueError, match="hybrid reward"):
        run_study(TuneConfig(variant="original"), 1, "sqlite:///:memory:", "s")


def test_two_workers_share_one_storage(tmp_path):
    storage = f"sqlite:///{tmp_path / 'tune.db'}"
    # Trials long enough (600 steps, 4 of them) that one worker's slower start-up under CI load (the wheel's
    # pip install beside it) cannot let the other finish the study alone: with 100-step trials it once did.
    workers = [
        subprocess.Popen(
            tune_command(storage, 4, "--output-dir", str(tmp_path / f"w{i}"), timesteps=600),
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    for worker in workers:
        _, err = worker.communicate(timeout=300)
        assert worker.returncode == 0, err[-2000:]
    study = optuna.load_study(study_name="kuka-reach", storage=storage)
    ran = [t for t in study.trials if tuning.SURPLUS not in t.user_attrs]
    assert len({t.number for t in ran}) == len({t.user_attrs["seed"] for t in ran}) == len(ran)
    assert len({t.user_attrs["worker"] for t in ran}) == 2  # both did trials, each is named
    # Issue #41: both workers asked for a trial while the last ones ran; the one not needed is not run.
    assert len(finished(study)) == 4
    assert all(t.state == TrialState.FAIL for t in study.trials if tuning.SURPLUS in t.user_attrs)


def test_interrupted_study_resumes_where_it_stopped(tmp_path):
    storage = f"sqlite:///{tmp_path / 'tune.db'}"
    command = tune_command(storage, 3, "--output-dir", str(tmp_path), timesteps=600)
    # faulthandler: a process still running long after Ctrl-C is made to print its threads' stacks (SIGABRT).
    process = subprocess.Popen(
        command, cwd=tmp_path, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONFAULTHANDLER": "1"}
    )
    wait_until(storage, lambda s: finished(s) and any(t.state == TrialState.RUNNING for t in s.trials))
    process.send_signal(signal.SIGINT)
    try:
        _, err = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGABRT)
        pytest.fail(f"still running 60 s after SIGINT; its stacks:\n{process.communicate(timeout=30)[1][-8000:]}")
    assert process.returncode == 130, err[-2000:]
    # One line, not Optuna's warning with the Ctrl-C's whole traceback.
    assert "error: KeyboardInterrupt" not in err and "resume study" in err
    study = optuna.load_study(study_name="kuka-reach", storage=storage)
    interrupted = [t for t in study.trials if t.state == TrialState.FAIL]
    assert len(interrupted) == 1 and len(finished(study)) >= 1
    subprocess.run(command, cwd=tmp_path, check=True, capture_output=True)
    study = optuna.load_study(study_name="kuka-reach", storage=storage)
    assert len(finished(study)) == 3
    # The interrupted trial's parameters were queued again and trained to the end.
    assert any(t.params == interrupted[0].params for t in finished(study))


def test_killed_workers_trial_is_retried_through_heartbeats(tmp_path):
    storage = f"sqlite:///{tmp_path / 'tune.db'}"
    beat = ["--heartbeat-interval", "1", "--grace-period", "3"]
    process = subprocess.Popen(
        tune_command(storage, 1, *beat, timesteps=5000),
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    # "worker" is recorded once every parameter is sampled: a kill before that would leave none to retry with.
    wait_until(storage, lambda s: any(t.state == TrialState.RUNNING and "worker" in t.user_attrs for t in s.trials))
    process.kill()  # no chance to clean up: only the missing heartbeat tells
    process.wait()
    time.sleep(4)
    # The same settings: a study refuses a rerun with others.
    subprocess.run(tune_command(storage, 1, *beat, timesteps=5000), cwd=tmp_path, check=True, capture_output=True)
    study = optuna.load_study(study_name="kuka-reach", storage=storage)
    first = study.trials[0]
    assert first.state == TrialState.FAIL
    retried = [t for t in study.trials if t.system_attrs.get("failed_trial") == first.number]
    assert retried and retried[0].params == first.params and retried[0].state == TrialState.COMPLETE


def test_sweep_runs_the_grid_and_plots(tmp_path):
    study = run_study(CONFIG, 3, f"sqlite:///{tmp_path / 'tune.db'}", "sweep", sweep=True, sampler_seed=0)
    points = {(t.params["constant"], t.params["value_index"]) for t in study.trials}
    assert len(points) == 3 and all(c in SWEEP_VALUES for c, _ in points)
    assert isinstance(study.pruner, optuna.pruners.NopPruner)  # a sweep measures every value it lists
    assert all(
        t.user_attrs["value"] == SWEEP_VALUES[t.params["constant"]][t.params["value_index"]] for t in study.trials
    )
    plot_sweep(study, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 5000
    # The best sweep point as an entry: its one constant moved, the others at the paper's values.
    best = study.best_trial
    entry = yaml.safe_load(write_best(study, CONFIG, tmp_path)[1].read_text())["KukaReach-v0"]
    reward = entry["env_wrapper"][0]["sb3_hybrid_ddpg.wrappers.HybridRewardWrapper"]
    assert reward[best.params["constant"]] == best.user_attrs["value"]


def test_best_yaml_trains_in_rl_zoo3(tmp_path):
    pytest.importorskip("rl_zoo3")
    study = run_study(CONFIG, 1, f"sqlite:///{tmp_path / 'tune.db'}", "s")
    _, yaml_path = write_best(study, CONFIG, tmp_path)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "rl_zoo3.train",
            "--algo",
            "ddpg",
            "--env",
            "KukaReach-v0",
            "--gym-packages",
            "sb3_hybrid_ddpg",
            "--conf-file",
            str(yaml_path),
            "-n",
            "80",
            "--eval-freq",
            "-1",
            "--log-folder",
            "logs",
            "--env-kwargs",
            "max_episode_steps:25",
            "-params",
            "learning_starts:40",
            "batch_size:16",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (tmp_path / "logs" / "ddpg" / "KukaReach-v0_1" / "KukaReach-v0.zip").is_file()


def test_postgresql_storage():
    url = os.environ.get("SB3_HYBRID_DDPG_POSTGRES_URL")
    if not url:
        if os.environ.get("CI"):
            pytest.fail("CI must provide SB3_HYBRID_DDPG_POSTGRES_URL (.ci/run starts a PostgreSQL server)")
        pytest.skip("no PostgreSQL server: set SB3_HYBRID_DDPG_POSTGRES_URL")
    name = f"pg-{os.getpid()}-{time.time_ns()}"
    study = run_study(CONFIG, 2, url, name)
    assert len(finished(study)) == 2
    assert optuna.load_study(study_name=name, storage=url).best_trial.number in (0, 1)
    optuna.delete_study(study_name=name, storage=url)


def test_postgresql_url_goes_to_the_installed_driver(monkeypatch):
    """postgresql:// works with psycopg 3 (SQLAlchemy's choice) and, where only psycopg2 is installed, with it."""
    from sb3_hybrid_ddpg import storage

    urls = []
    monkeypatch.setattr(storage, "RDBStorage", lambda url, **kwargs: urls.append(url))
    storage.make_storage("postgresql://u:p@127.0.0.1/db")
    monkeypatch.setattr(storage.importlib.util, "find_spec", lambda name: None)
    storage.make_storage("postgresql://u:p@127.0.0.1/db")
    assert urls == ["postgresql://u:p@127.0.0.1/db", "postgresql+psycopg2://u:p@127.0.0.1/db"]


def test_tune_on_another_env_from_the_command_line(tmp_path):
    storage = f"sqlite:///{tmp_path / 'goal.db'}"
    command = tune_command(
        storage, 1, "--env", "KukaReachGoal-v0", "--variant", "potential", "--output-dir", str(tmp_path)
    )
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    best = json.loads((tmp_path / "best_trial.json").read_text())
    assert "KukaReachGoal-v0" in (tmp_path / "best_ddpg.yml").read_text()
    # One seed: the trial's value is its score, test successes over the 2 test episodes less the length tie-break.
    attrs = best["user_attrs"]
    assert attrs["success_rate"] * 2 in (0, 1, 2)
    assert best["value"] == pytest.approx(attrs["success_rate"] - 1e-3 * attrs["mean_episode_length"] / 20)
    # best_ddpg.yml trains the best trial as it trained: the study's --hyperparams and the trial's buffer, HER's
    # kwargs in a HER buffer (they went into the flat ranked buffer, and rl-zoo3 failed with a TypeError).
    pytest.importorskip("rl_zoo3")
    entry = yaml.safe_load((tmp_path / "best_ddpg.yml").read_text())["KukaReachGoal-v0"]
    assert entry["batch_size"] == TINY["batch_size"] and "EpisodeRankedHerReplayBuffer" in entry["replay_buffer_class"]
    assert entry["replay_buffer_kwargs"]["priority_weight"] == best["params"]["priority_weight"]
    zoo = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ddpg", "--env", "KukaReachGoal-v0", "--gym-packages",
           "sb3_hybrid_ddpg", "--conf-file", str(tmp_path / "best_ddpg.yml"), "-n", "100", "--eval-freq", "-1",
           "--log-folder", str(tmp_path / "logs")]  # fmt: skip
    done = subprocess.run(zoo, capture_output=True, text=True, check=False, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]


def test_a_study_whose_trials_keep_failing_stops_with_the_reason(tmp_path, monkeypatch):
    from sb3_hybrid_ddpg import runs

    def broken(*args, **kwargs):  # what the checks up front cannot see: a failure inside every trial
        raise RuntimeError("the GPU fell off")

    monkeypatch.setattr(runs, "build_model", broken)
    with pytest.raises(tuning.RunError, match="3 trials in a row failed, the last with: RuntimeError: the GPU fell"):
        run_study(CONFIG, 5, f"sqlite:///{tmp_path / 'broken.db'}", "broken")


def test_values_train_refuses_are_refused_before_any_trial(tmp_path):
    """Issue #41: they were written into the study as three failed trials first."""
    broken = TuneConfig(**{**vars(CONFIG), "hyperparams": {**TINY, "batch_size": "sixteen"}})
    with pytest.raises(ValueError, match="batch_size must be an integer"):
        run_study(broken, 5, f"sqlite:///{tmp_path / 'broken.db'}", "broken")
    assert not (tmp_path / "broken.db").exists()


def test_a_trial_scores_the_mean_over_its_seeds_and_the_random_sampler_runs(tmp_path):
    config = TuneConfig(**{**vars(CONFIG), "seeds_per_trial": 2})
    study = run_study(config, 2, f"sqlite:///{tmp_path / 'tune.db'}", "s", sampler_name="random", sampler_seed=0)
    assert isinstance(study.sampler, optuna.samplers.RandomSampler)
    assert [t.user_attrs["seeds"] for t in study.trials] == [[0, 1], [2, 3]]
    for trial in study.trials:
        assert len(trial.user_attrs["seed_scores"]) == 2
        assert trial.value == pytest.approx(sum(trial.user_attrs["seed_scores"]) / 2)
        # The second seed reports after the first one's steps: the pruner compares seed n with seed n.
        assert max(trial.intermediate_values) > config.timesteps
        assert 0.9 <= trial.params["gamma"] <= 0.99


@pytest.mark.parametrize(
    ("flag", "value"), [("--seeds-per-trial", "0"), ("--sampler", "grid")], ids=["seeds-per-trial", "sampler"]
)
def test_bad_tune_arguments_end_in_one_line(tmp_path, flag, value):
    result = subprocess.run(
        tune_command(f"sqlite:///{tmp_path / 'tune.db'}", 1, flag, value), capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and flag in result.stderr, result.stderr


def test_pruning_waits_for_the_first_seed(tmp_path):
    # Early tests score ~0 for every trial: pruning there is pruning on noise.
    assert prune_after(TuneConfig(timesteps=15000, seeds_per_trial=3)) == 15000
    assert prune_after(TuneConfig(timesteps=15000)) == 7500
    study = run_study(TuneConfig(timesteps=400, eval_every=200, eval_episodes=1), 0, f"sqlite:///{tmp_path}/t.db", "p")
    assert study.pruner._n_warmup_steps == 200  # type: ignore[attr-defined]


def test_the_default_storage_works_from_a_fresh_folder(tmp_path, monkeypatch):
    from sb3_hybrid_ddpg.cli import main

    monkeypatch.chdir(tmp_path)
    # tune_command()'s arguments without --storage: the default sqlite:///runs/tune.db, whose runs/ did not exist.
    args = tune_command("unused", 1)[3:]
    del args[1:3]
    main([*args, "--output-dir", str(tmp_path / "out")])
    assert (tmp_path / "runs" / "tune.db").is_file() and (tmp_path / "out" / "best_trial.json").is_file()


def test_a_bad_env_is_refused_before_any_trial_and_a_study_keeps_its_settings(tmp_path, capsys):
    from sb3_hybrid_ddpg.cli import main

    storage = f"sqlite:///{tmp_path / 'tune.db'}"
    with pytest.raises(SystemExit) as stopped:
        main([*tune_command(storage, 1, "--env", "Pendulum-v1")[3:], "--output-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and len(err.strip().splitlines()) == 1 and "distance" in err
    assert not optuna.get_all_study_summaries(storage)  # nothing written into any study
    main([*tune_command(storage, 1)[3:], "--output-dir", str(tmp_path)])
    main([*tune_command(storage, 1)[3:], "--output-dir", str(tmp_path)])  # it holds 1 finished trial: none more
    assert len(optuna.load_study(study_name="kuka-reach", storage=storage).trials) == 1
    with pytest.raises(SystemExit) as stopped:
        main([*tune_command(storage, 2, timesteps=200)[3:], "--output-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and "timesteps" in err and "--study-name" in err


def test_best_yaml_builds_what_the_best_trial_trained(tmp_path, monkeypatch):
    from sb3_hybrid_ddpg import runs

    built = []
    describe = runs.describe
    monkeypatch.setattr(runs, "describe", lambda *args: built.append(describe(*args)) or built[-1])
    study = run_study(CONFIG, 1, f"sqlite:///{tmp_path / 'tune.db'}", "s")
    _, yaml_path = write_best(study, CONFIG, tmp_path)
    (entry,) = yaml.safe_load(yaml_path.read_text()).values()
    # The YAML through the package's run path, as a user would train it: the same reward, buffer and algorithm.
    runs.train_run(tmp_path / "again", variant=CONFIG.variant, timesteps=60, entry=entry, eval_episodes=1, verbose=0)
    trial, again = built
    assert again["reward"] == trial["reward"] and again["reward"]["wrapper"] == "HybridRewardWrapper"
    assert again["buffer"] == trial["buffer"]
    for key in ("gamma", "learning_rate", "batch_size", "policy_kwargs"):
        assert again["hyperparams"][key] == trial["hyperparams"][key], key
    assert trial["reward"]["gamma"] == trial["hyperparams"]["gamma"]  # one discount for the shaping and the algorithm


def test_tune_trains_an_entry_that_normalises_and_its_best_entry_keeps_it(tmp_path):
    storage = f"sqlite:///{tmp_path / 'n.db'}"
    normalize = "dict(norm_obs=True, norm_reward=False)"
    command = tune_command(storage, 1, "--output-dir", str(tmp_path))
    command[command.index("--hyperparams") + 1] = json.dumps({**TINY, "normalize": normalize})
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert yaml.safe_load((tmp_path / "best_ddpg.yml").read_text())["KukaReach-v0"]["normalize"] == normalize
