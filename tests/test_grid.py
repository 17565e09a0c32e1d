"""The benchmarks' engine (benchmarks/grid.py on Ray): a grid survives a killed worker and resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import records  # noqa: E402


def head_commit() -> str:
    return subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, cwd=BENCHMARKS
    ).stdout.strip()


def descends_from(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        try:
            pid = int((Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            return False
    return False


def running_runs(grid_pid: int) -> list[int]:
    """The grid's Ray workers executing a run (Ray titles a busy worker ``ray::<task function>``): only those
    under this test's grid, never a study that runs beside the tests on the same machine."""
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            busy = proc.name.isdigit() and (proc / "cmdline").read_bytes().startswith(b"ray::train_curve")
            if busy and descends_from(int(proc.name), grid_pid):
                pids.append(int(proc.name))
        except OSError:
            continue
    return pids


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds Ray's workers through /proc")
def test_grid_completes_every_run_once_after_a_worker_is_killed(tmp_path: Path) -> None:
    folder = tmp_path / "grid"
    command = [sys.executable, str(BENCHMARKS / "cross_task.py"), "--smoke", "--tasks", "Pendulum-v1"]
    command += ["--methods", "ddpg", "ddpg_ranked", "--seeds", "0", "1", "--name", str(folder), "--workers", "2"]
    grid = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = None
    deadline = time.monotonic() + 180
    # Mid-run: once a run has written its first test, kill a worker that is running one.
    while killed is None and grid.poll() is None and time.monotonic() < deadline:
        started = any(not json.loads(p.read_text()).get("finished") for p in folder.glob("*/*.json"))
        workers = running_runs(grid.pid)
        if started and workers:
            os.kill(workers[0], signal.SIGKILL)
            killed = workers[0]
        time.sleep(0.02)
    output = grid.communicate(timeout=300)[0]
    assert killed is not None, output
    assert grid.returncode == 0, output
    expected = sorted(f"{method}_seed{seed}.json" for method in ("ddpg", "ddpg_ranked") for seed in (0, 1))
    assert sorted(p.name for p in (folder / "Pendulum-v1").glob("*.json")) == expected
    for path in (folder / "Pendulum-v1").glob("*.json"):
        record = records.load(path)
        assert record["finished"], path.name
        # Once: a restarted run starts its record anew, it does not append to the killed attempt's.
        assert [point["timesteps"] for point in record["curve"]] == [100, 200, 300], path.name
        steps = [episode["t"] for episode in record["episodes"]]
        assert steps == sorted(steps) and len(steps) == len(set(steps)), path.name
        # The command that made it, as typed from the repository root, and the commit it ran at.
        assert record["command"] == "python benchmarks/cross_task.py " + " ".join(command[2:]), record["command"]
        assert record["commit"] == head_commit(), record["commit"]
    # A record made when the YAML said otherwise: kept, and the rerun names what changed.
    stale = folder / "Pendulum-v1" / "ddpg_seed0.json"
    record = json.loads(stale.read_text())
    record["hyperparams"]["learning_rate"] = 0.5
    stale.write_text(json.dumps(record))
    again = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "4 of 4 runs already done" in again.stdout
    kept = "kept Pendulum-v1/ddpg_seed0: trained with other hyperparameters than its method gives now"
    assert f"{kept} (learning_rate: 0.5 ->" in again.stdout
    assert again.stdout.count("kept ") == 1, again.stdout
