"""Issue #41: nothing lost — the run folder's lock, every stop signal, overwrite at any depth, resume's bounds."""

import errno
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from stable_baselines3 import DDPG
from stable_baselines3.common.callbacks import BaseCallback

from sb3_hybrid_ddpg import checkpoints
from sb3_hybrid_ddpg.rundir import LOCK, RunBusyError, RunError, RunLock, foreign_files
from sb3_hybrid_ddpg.runs import train_run

TINY = {
    "policy_kwargs": {"net_arch": [16]},
    "learning_starts": 50,
    "batch_size": 16,
    "env_kwargs": {"max_episode_steps": 50},
}


def command(out, *extra, hyperparams=TINY):
    return [sys.executable, "-m", "sb3_hybrid_ddpg", "train", "--output-dir", str(out), "--no-progress-bar",
            "--eval-episodes", "1", "--hyperparams", json.dumps(hyperparams), *extra]  # fmt: skip


def start(out, *extra, hyperparams=TINY):
    return subprocess.Popen(
        command(out, *extra, hyperparams=hyperparams),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def wait_for(predicate, process, timeout=120.0, poll=0.01):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        assert process.poll() is None, process.communicate()[1][-3000:]
        time.sleep(poll)
    raise AssertionError("timed out")


def run(*args):
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    return done.returncode, done.stdout, done.stderr


def read(path):
    return json.loads(path.read_text())


def test_a_second_process_on_a_held_folder_is_refused_in_one_line(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    lock = RunLock(out).acquire()
    try:
        code, _, err = run(*command(out, "--timesteps", "100"))
        assert code == 1 and len(err.strip().splitlines()) == 1 and "in use by another process" in err, err
        assert f"pid {os.getpid()}" in err  # it names the holder
        assert sorted(p.name for p in out.iterdir()) == [LOCK]  # the refused process wrote nothing
        with pytest.raises(RunBusyError):
            RunLock(out).acquire()
    finally:
        lock.release()
    assert not out.exists() or not any(out.iterdir())


def test_two_processes_started_into_one_folder_at_once_train_one_run(tmp_path):
    """The issue's race: both passed the "not empty" check and interleaved their logs."""
    out = tmp_path / "race"
    processes = [start(out, "--timesteps", "200", "--seed", str(seed)) for seed in (1, 2)]
    results = [(p.wait(timeout=300), p.communicate()[1]) for p in processes]
    codes = sorted(code for code, _ in results)
    assert codes[0] == 0 and codes[1] in (1, 2), results  # the loser: the lock (1) or the finished run (2)
    loser = next(err for code, err in results if code != 0)
    assert len(loser.strip().splitlines()) == 1, loser
    winner_seed = read(out / "run.json")["seed"]
    assert DDPG.load(out / "model.zip").seed == winner_seed
    rows = (out / "0.monitor.csv").read_text().splitlines()[2:]
    assert rows and all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)  # no interleaved lines
    assert not (out / LOCK).exists()


def test_sigterm_in_training_writes_a_checkpoint_that_resume_continues(tmp_path):
    out = tmp_path / "run"
    process = start(out, "--timesteps", "100000")
    wait_for(lambda: (out / "progress.csv").is_file() and (out / "progress.csv").stat().st_size > 0, process)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    assert "stopped by SIGTERM: checkpoint saved" in err and "--resume" in err
    at = checkpoints.steps_of(checkpoints.latest_checkpoint(out))
    code, stdout, err = run(*command(out, "--resume", "--timesteps", str(at + 100)))
    assert code == 0, err
    assert f"at {at} steps, 100 to go" in stdout
    assert read(out / "run.json")["trained_timesteps"] == at + 100


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
def test_a_stop_in_the_final_evaluation_leaves_a_run_that_resume_finishes(tmp_path, signum):
    out = tmp_path / "run"
    # Long test episodes: the evaluation is still running when the signal comes.
    args, hyperparams = ("--timesteps", "200", "--eval-episodes", "8"), {**TINY, "env_kwargs": {}}
    process = start(out, *args, hyperparams=hyperparams)
    wait_for(lambda: (out / "model.zip").is_file(), process)  # written before the evaluation starts
    process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    assert process.returncode == (143 if signum == signal.SIGTERM else -signal.SIGKILL), err
    assert read(out / "run.json")["status"] == "running" and not (out / "eval.json").exists()
    code, _, err = run(*command(out, *args, "--resume", hyperparams=hyperparams))
    assert code == 0, err
    assert read(out / "run.json")["status"] == "finished" and (out / "eval.json").is_file()


def _before_run_json(out):
    return (out / "0.monitor.csv").is_file() and not (out / "run.json").exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_while_the_envs_are_made_leaves_nothing(tmp_path, signum):
    out = tmp_path / "sub" / "run"
    process = start(out, "--timesteps", "200", "--n-envs", "30")
    wait_for(lambda: _before_run_json(out), process, poll=0.002)
    process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 128 + signum, err
    assert "before training started: nothing was saved" in err
    assert not (tmp_path / "sub").exists()  # the folders it created go too


def test_a_start_killed_while_its_envs_are_made_does_not_block_the_folder(tmp_path):
    """SIGKILL (an OOM kill) before run.json: a plain rerun, as `make train` does, starts anew."""
    out = tmp_path / "run"
    process = start(out, "--timesteps", "200", "--n-envs", "30")
    wait_for(lambda: _before_run_json(out), process, poll=0.002)
    process.kill()
    process.wait(timeout=30)
    assert (out / LOCK).is_file()  # what marks the dead start as one of ours
    code, _, err = run(*command(out, "--timesteps", "200"))
    assert code == 0, err
    assert "removed what a start killed before it began left" in err
    assert read(out / "run.json")["status"] == "finished" and read(out / "run.json")["n_envs"] == 1
    assert not list(out.glob("[1-9]*.monitor.csv"))  # the dead start's 30 monitor files are gone


def test_an_abandoned_start_is_not_cleared_when_the_folder_holds_a_users_file(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK).write_text("{}")  # a stale lock from a killed start ...
    (out / "0.monitor.csv").write_text("x")
    (out / "notes.txt").write_text("mine")  # ... beside a file of the user's
    code, _, err = run(*command(out, "--timesteps", "100"))
    assert code == 2 and "is not empty" in err, err
    assert (out / "notes.txt").read_text() == "mine" and (out / "0.monitor.csv").read_text() == "x"


def test_overwrite_refuses_a_users_file_at_any_depth(tmp_path):
    out = tmp_path / "run"
    assert run(*command(out, "--timesteps", "100"))[0] == 0
    keep = out / "tb" / "sub_user" / "keep.txt"
    keep.parent.mkdir()
    keep.write_text("x")
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "mine.txt").write_text("y")
    code, _, err = run(*command(out, "--timesteps", "100", "--overwrite"))
    assert code == 1 and "tb/sub_user/" in err and "checkpoints/mine.txt" in err and "overwrite refused" in err, err
    assert keep.read_text() == "x" and (out / "checkpoints" / "mine.txt").read_text() == "y"
    assert foreign_files(out) == ["checkpoints/mine.txt", "tb/sub_user/"]


def test_a_link_in_a_run_folder_is_not_the_runs(tmp_path):
    out = tmp_path / "run"
    (out / "tb").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (out / "tb" / "events.out.tfevents.1").symlink_to(tmp_path / "elsewhere")
    assert foreign_files(out) == ["tb/events.out.tfevents.1"]


def test_resume_below_the_checkpoint_is_refused_and_keeps_the_checkpoint(tmp_path):
    out = tmp_path / "run"
    process = start(out, "--timesteps", "100000", "--checkpoint-every", "200")
    wait_for(lambda: checkpoints.latest_checkpoint(out) is not None, process)
    process.kill()
    process.wait(timeout=30)
    checkpoint = checkpoints.latest_checkpoint(out)
    at = checkpoints.steps_of(checkpoint)
    code, _, err = run(*command(out, "--resume", "--timesteps", str(at - 1)))
    assert code == 1 and f"the run is at {at} steps" in err, err
    assert (checkpoint / "replay_buffer.pkl").is_file() and read(out / "run.json")["status"] == "running"
    # Resuming to a lower total than first asked, above the checkpoint: run.json says the total it trained to.
    code, _, err = run(*command(out, "--resume", "--timesteps", str(at + 50)))
    assert code == 0, err
    recorded = read(out / "run.json")
    assert recorded["timesteps"] == recorded["trained_timesteps"] == at + 50


def test_a_checkpoint_that_cannot_be_written_leaves_no_partial_copy(tmp_path, monkeypatch):
    out = tmp_path / "run"
    model = DDPG("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, learning_starts=10, seed=0)
    model.learn(20)
    first = checkpoints.write_checkpoint(out, model, [])

    def full_disk(path):
        raise OSError(errno.ENOSPC, "No space left on device")

    model.num_timesteps += 10
    monkeypatch.setattr(model, "save_replay_buffer", full_disk)
    with pytest.raises(OSError, match="No space"):
        checkpoints.write_checkpoint(out, model, [])
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [first.name]  # the older one is kept whole


class _Poison(BaseCallback):
    """Turns the actor's weights into NaN mid-training: what a learning rate far too large does."""

    def _on_step(self) -> bool:
        if self.num_timesteps == 80:
            with torch.no_grad():
                for parameter in self.model.policy.parameters():
                    parameter.fill_(float("nan"))
        return True


@pytest.mark.parametrize("env_id", ["KukaReach-v0", "Pendulum-v1"])  # Kuka refuses NaN actions, Pendulum takes them
def test_divergence_is_named_and_recorded(tmp_path, env_id):
    out = tmp_path / "run"
    with pytest.raises(RunError, match=r"training diverged at step 8[01].*lower learning_rate"):
        train_run(out, env_id=env_id, timesteps=300, hyperparams=TINY, eval_episodes=0, callbacks=[_Poison()])
    assert read(out / "run.json")["status"] == "diverged"


def test_sighup_under_nohup_is_still_ignored(tmp_path):
    """A terminal closing on `nohup python -m sb3_hybrid_ddpg train &` must not stop the run; SIGTERM still does."""
    out = tmp_path / "run"
    process = subprocess.Popen(
        command(out, "--timesteps", "100000"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN),  # what nohup does
    )
    wait_for(lambda: (out / "progress.csv").is_file() and (out / "progress.csv").stat().st_size > 0, process)
    process.send_signal(signal.SIGHUP)
    time.sleep(2)
    assert process.poll() is None
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143 and "checkpoint saved" in err, err


def test_a_stop_signal_in_training_lands_at_the_next_env_step(tmp_path, monkeypatch):
    """The handler raises nothing inside what the process was doing (a TensorBoard write, an Optuna transaction):
    what a callback had begun when the signal came is finished, and the stop comes at the next step."""
    from sb3_hybrid_ddpg import cli

    class SignalMidWrite(BaseCallback):
        finished_writes = 0

        def _on_step(self):
            if self.num_timesteps == 120:
                os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here, at once
                time.sleep(0.01)
                SignalMidWrite.finished_writes += 1  # the rest of the "write"
            return True

    steps = []

    class Steps(BaseCallback):
        def _on_step(self):
            steps.append(self.num_timesteps)
            return True

    previous = {number: signal.getsignal(number) for number in cli.STOP_SIGNALS}  # the handler ignores them all
    signal.signal(signal.SIGTERM, cli._stop)
    try:
        with pytest.raises(cli.Stopped, match="SIGTERM"):
            hooks = [SignalMidWrite(), Steps()]
            train_run(tmp_path / "run", timesteps=1000, entry=TINY, eval_episodes=0, callbacks=hooks, verbose=0)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    assert SignalMidWrite.finished_writes == 1 and steps[-1] == 120  # stopped before step 121's callbacks
    assert checkpoints.steps_of(checkpoints.latest_checkpoint(tmp_path / "run")) == 121


def test_a_stop_signal_while_output_is_silenced_leaves_the_descriptors_whole(tmp_path, monkeypatch, request):
    """PyBullet's C output goes to the null device while an env is made; a stop that lands as the descriptors are put
    back (in the flush of C's buffers) must not leave them there: the run's last words would be lost (seen as a flake
    of test_a_stop_while_the_envs_are_made_leaves_nothing under load)."""
    from sb3_hybrid_ddpg import cli
    from sb3_hybrid_ddpg.envs import quiet

    streams = [(tmp_path / f"{name}.txt").open("w") for name in ("stdout", "stderr")]
    for stream in streams:
        request.addfinalizer(stream.close)
    monkeypatch.setattr(sys, "stdout", streams[0])
    monkeypatch.setattr(sys, "stderr", streams[1])
    before = [os.fstat(stream.fileno()) for stream in streams]

    class Library:  # ctypes.CDLL(None): the stop lands in its fflush, the worst moment
        def __init__(self, name):
            pass

        def fflush(self, stream):
            os.kill(os.getpid(), signal.SIGTERM)  # the handler raises as this call returns

    monkeypatch.setattr(quiet.ctypes, "CDLL", Library)
    previous = {number: signal.getsignal(number) for number in cli.STOP_SIGNALS}  # the handler ignores them all
    signal.signal(signal.SIGTERM, cli._stop)
    try:
        with pytest.raises(cli.Stopped, match="SIGTERM"), quiet.quiet_output():
            print("silenced", flush=True)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    for stream, stat in zip(streams, before, strict=True):
        assert os.path.samestat(os.fstat(stream.fileno()), stat)
        print("heard", file=stream, flush=True)
    assert [(tmp_path / f"{name}.txt").read_text() for name in ("stdout", "stderr")] == ["heard\n", "heard\n"]
