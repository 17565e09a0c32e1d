"""Issue #44 (5): the exported actor equals SB3's predict, and the control loop clamps what a real arm needs."""

import json
import time

import numpy as np
import pytest
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer

import sb3_hybrid_ddpg  # noqa: F401  (registers the envs)
from sb3_hybrid_ddpg.cli import main

pytest.importorskip("onnxruntime")
from sb3_hybrid_ddpg.control import SimulatedArm, run_loop
from sb3_hybrid_ddpg.export import OnnxPolicy, check_parity, export_onnx


@pytest.mark.parametrize(
    ("algo", "env_id"),
    [
        *((algo, env_id) for algo in (DDPG, TD3, SAC) for env_id in ("KukaReach-v0", "KukaReachGoal-v0")),
        (TD3, "Pendulum-v1"),  # an action space other than [-1, 1]: the rescaling is in the graph
        (SAC, "Pendulum-v1"),
    ],
)
def test_onnx_actions_equal_predict_on_1000_observations(tmp_path, algo, env_id):
    goal = "Goal" in env_id
    model = algo(
        "MultiInputPolicy" if goal else "MlpPolicy",
        env_id,
        policy_kwargs={"net_arch": [32, 32]},
        buffer_size=500,
        seed=0,
        **({"replay_buffer_class": HerReplayBuffer} if goal else {}),
    )
    path = export_onnx(model, tmp_path / "actor.onnx")
    assert check_parity(model, path, n=1000) <= 1e-5
    # One observation as the env gives it, not a batch: predict's shape.
    obs = model.observation_space.sample()
    assert OnnxPolicy(path).predict(obs)[0].shape == model.predict(obs, deterministic=True)[0].shape


def test_the_command_line_exports_a_run_and_says_how_close_it_is(tmp_path, capsys):
    out = tmp_path / "run"
    hp = {"policy_kwargs": {"net_arch": [16]}, "learning_starts": 50, "env_kwargs": {"max_episode_steps": 50}}
    main(["train", "--output-dir", str(out), "--timesteps", "100", "--eval-episodes", "1", "--no-progress-bar",
          "--hyperparams", json.dumps(hp)])  # fmt: skip
    capsys.readouterr()
    main(["export", str(out)])
    said = capsys.readouterr().out
    assert (out / "actor.onnx").is_file() and "largest difference from predict on 1000 observations" in said
    difference = float(said.rsplit(" ", 1)[-1])
    assert difference <= 1e-5
    with pytest.raises(SystemExit) as refused:  # an existing file is never replaced unasked
        main(["export", str(out)])
    assert refused.value.code == 2 and "--overwrite" in capsys.readouterr().err
    main(["export", str(out), "--overwrite", "--output", str(tmp_path / "elsewhere.onnx")])
    assert (tmp_path / "elsewhere.onnx").is_file()


class _Constant:
    def __init__(self, value, delay=0.0):
        self.value, self.delay = value, delay

    def predict(self, obs, deterministic=True):
        time.sleep(self.delay)
        return np.full(7, self.value, dtype=np.float32), None


class _Recorded(SimulatedArm):
    """The simulated arm, keeping every command it got and the joints it read before it."""

    def __init__(self):
        super().__init__(seed=0)
        self.sent, self.before = [], []

    def command(self, joint_targets):
        self.sent.append(joint_targets.copy())
        self.before.append(self.read()[1].copy())
        super().command(joint_targets)


def test_the_loop_clamps_each_step_and_the_joint_limits():
    arm = _Recorded()
    report = run_loop(_Constant(5.0), arm, cycles=120, realtime=False, limit_margin=0.02)
    sent, before = np.array(arm.sent), np.array(arm.before)
    assert report.clamped == 120 and report.stopped_at is None and len(sent) == 120
    inside = (before >= arm.lower + 0.02) & (before <= arm.upper - 0.02)  # (the simulated arm overshoots a limit)
    assert np.all(np.abs(sent - before)[inside] <= 0.05 + 1e-12)  # an action of 5 is still one largest step
    assert np.all(sent <= arm.upper - 0.02 + 1e-12)  # never a command closer than the margin to a limit
    assert np.any(np.isclose(sent[-1], arm.upper - 0.02))  # and it did push against one
    arm.close()


def test_the_watchdog_stops_the_arm_on_a_late_cycle():
    arm = SimulatedArm(seed=0)
    before = arm.env.robot.joint_state()[0]
    report = run_loop(_Constant(1.0, delay=0.05), arm, rate_hz=30, cycles=10, realtime=False)
    assert report.stopped_at == 0 and arm.stopped and not report.cycle_s  # no stale command was sent
    for _ in range(10):
        arm.env._require_client().stepSimulation()
    assert np.abs(arm.env.robot.joint_state()[0] - before).max() < 0.01
    arm.close()


def test_the_loop_runs_at_its_rate_and_reports_its_timing():
    arm = SimulatedArm(seed=0)
    start = time.perf_counter()
    # A generous watchdog: this test is about the pacing; a loaded CI machine may hold a cycle past one period.
    report = run_loop(_Constant(0.0), arm, rate_hz=50, cycles=25, watchdog_s=1.0)
    assert time.perf_counter() - start == pytest.approx(0.5, abs=0.2)
    summary = report.summary()
    assert summary["cycles"] == 25 and summary["stopped_by_watchdog_at"] is None
    # The report's timing is its cycles' own, in ms (how fast is the actor latency benchmark's to say, not a test's).
    assert len(report.policy_s) == 25 and all(0 < p <= c for p, c in zip(report.policy_s, report.cycle_s, strict=True))
    assert summary["policy_ms_p99"] == pytest.approx(1000 * np.percentile(report.policy_s, 99))
    arm.close()


class _TowardTarget:
    """A Cartesian policy: a step of at most ``max_ee_step`` per axis toward the observed target."""

    def __init__(self, max_ee_step):
        self.max_ee_step = max_ee_step

    def predict(self, obs, deterministic=True):
        return np.clip(obs[20:23] / self.max_ee_step, -1, 1).astype(np.float32), None


def test_the_loop_runs_an_end_effector_policy_through_the_arms_inverse_kinematics():
    arm = SimulatedArm(seed=0, env_kwargs={"control_mode": "ee", "max_ee_step": 0.01})
    start = arm.info["distance"]
    report = run_loop(_TowardTarget(0.01), arm, cycles=120, realtime=False, max_ee_step=0.01)
    assert report.stopped_at is None and start > 0.1 and arm.info["distance"] < 0.01
    arm.close()
    with pytest.raises(ValueError, match="end_effector and inverse_kinematics"):
        run_loop(_TowardTarget(0.01), object(), cycles=1, max_ee_step=0.01)


def test_a_run_that_normalises_its_observations_keeps_tests_resumes_and_exports_them(tmp_path, capsys):
    """rl-zoo3's ``normalize`` key: honoured by train (it was refused), its statistics beside model.zip and in each
    checkpoint, continued on resume, applied by evaluate and folded into the exported actor (parity checked)."""
    import pickle

    from sb3_hybrid_ddpg.evaluation import act, load_model
    from sb3_hybrid_ddpg.factory import make_env

    out = tmp_path / "run"
    hp = {
        "policy_kwargs": {"net_arch": [16]},
        "learning_starts": 50,
        "env_kwargs": {"max_episode_steps": 50},
        "normalize": "{'norm_obs': True, 'norm_reward': False}",
    }
    train = ["train", "--output-dir", str(out), "--eval-episodes", "1", "--no-progress-bar"]
    main([*train, "--timesteps", "200", "--hyperparams", json.dumps(hp)])
    run = json.loads((out / "run.json").read_text())
    assert run["normalization"]["norm_obs"] is True and run["normalization"]["norm_reward"] is False
    assert run["normalization"]["gamma"] == run["hyperparams"]["gamma"]
    with open(out / "vecnormalize.pkl", "rb") as file:
        first = pickle.load(file).obs_rms.count
    assert first >= 200
    main([*train, "--resume", "--timesteps", "300"])  # a finished run trained on: its statistics go on
    with open(out / "vecnormalize.pkl", "rb") as file:
        assert pickle.load(file).obs_rms.count >= first + 100
    env = make_env("KukaReach-v0", "original")
    model = load_model(out / "model.zip", "ddpg", env)
    normalizer = model.get_vec_normalize_env()
    assert normalizer is not None and not normalizer.training
    obs = env.reset()
    assert np.array_equal(act(model, obs), model.predict(normalizer.normalize_obs(obs), deterministic=True)[0])
    assert not np.allclose(act(model, obs), model.predict(obs, deterministic=True)[0])
    capsys.readouterr()
    main(["export", str(out)])
    assert float(capsys.readouterr().out.rsplit(" ", 1)[-1]) <= 1e-5
