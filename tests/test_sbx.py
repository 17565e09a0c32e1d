"""The package's parts with SBX (Stable Baselines Jax): every cell of docs/sbx.md's "works with" table is a test here.

SBX's algorithms take SB3's replay buffers as they are; each test trains a few hundred steps, saves the model and the
buffer, loads both into a new model, checks that it acts and samples as the saved one did, and trains on.
"""

import json
import os

import numpy as np
import pytest

# One XLA thread, as tests keep one torch thread (conftest.py): read once, at JAX's first computation.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
sbx = pytest.importorskip("sbx")
import jax  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.utils import set_random_seed  # noqa: E402

import sb3_hybrid_ddpg  # noqa: E402, F401
from sb3_hybrid_ddpg import RewardRankedDictReplayBuffer, RewardRankedReplayBuffer  # noqa: E402
from sb3_hybrid_ddpg.factory import build_model, make_env  # noqa: E402
from sb3_hybrid_ddpg.her import EpisodeRankedHerReplayBuffer, SuccessTerminalHerReplayBuffer  # noqa: E402
from sb3_hybrid_ddpg.prioritized import (  # noqa: E402
    PrioritizedDictReplayBuffer,
    PrioritizedHerReplayBuffer,
    PrioritizedReplayBuffer,
)
from sb3_hybrid_ddpg.ranking import EMPTY  # noqa: E402
from sb3_hybrid_ddpg.runs import train_run  # noqa: E402

#: SBX's off-policy algorithms for continuous actions (its DQN takes discrete ones, which no part here serves).
ALGOS = {"DDPG": sbx.DDPG, "TD3": sbx.TD3, "SAC": sbx.SAC, "TQC": sbx.TQC, "CrossQ": sbx.CrossQ}
FLAT = [RewardRankedReplayBuffer]
GOAL = [RewardRankedDictReplayBuffer, EpisodeRankedHerReplayBuffer, SuccessTerminalHerReplayBuffer]
#: SBX's DDPG has MlpPolicy only (a Dict observation is refused by SB3's policy lookup, one line).
CELLS = [(a, b) for a in ALGOS for b in FLAT] + [(a, b) for a in ALGOS if a != "DDPG" for b in GOAL]


@pytest.fixture(scope="module", autouse=True)
def _jax_compilation_cache(tmp_path_factory):
    # Each new model compiles its jitted step again (its apply functions are new objects); the same networks' XLA
    # programs come back from a cache on disk, so a test costs a second instead of ten.
    jax.config.update("jax_compilation_cache_dir", str(tmp_path_factory.mktemp("jax_cache")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _model(algo, buffer_class, n_envs, **kwargs):
    env_id = "KukaReach-v0" if buffer_class in [*FLAT, PrioritizedReplayBuffer] else "KukaReachGoal-v0"
    env = make_vec_env(env_id, n_envs=n_envs, seed=0, env_kwargs={"max_episode_steps": 50})
    policy = "MlpPolicy" if env_id == "KukaReach-v0" else "MultiInputPolicy"
    return ALGOS[algo](
        policy,
        env,
        replay_buffer_class=buffer_class,
        buffer_size=400,
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32]},
        seed=0,
        **kwargs,
    )


def _stored(buffer):
    """What a buffer holds that its sampling depends on: its arrays, the ranked buffers' tiers, HER's episodes."""
    rows = buffer.observations if isinstance(buffer.observations, np.ndarray) else buffer.observations["observation"]
    state = {"rows": rows, "rewards": buffer.rewards}
    for name in ("tiers", "ep_start", "ep_length"):
        if hasattr(buffer, name):
            state[name] = getattr(buffer, name)
    return state


@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.parametrize("algo, buffer_class", CELLS, ids=[f"{a}-{b.__name__}" for a, b in CELLS])
def test_sbx_trains_saves_and_loads_with_the_part(algo, buffer_class, n_envs, tmp_path):
    model = _model(algo, buffer_class, n_envs)
    model.learn(200)
    buffer = model.replay_buffer
    assert type(buffer) is buffer_class and buffer.size() * n_envs >= 200 - n_envs
    if hasattr(buffer, "tiers"):  # the ranked buffers labelled what they held when SBX sampled
        assert np.count_nonzero(buffer.tiers != EMPTY) >= 100
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = ALGOS[algo].load(tmp_path / "model", env=model.get_env())
    loaded.load_replay_buffer(tmp_path / "buffer.pkl", truncate_last_traj=False)
    observation = model.get_env().reset()
    np.testing.assert_allclose(
        loaded.predict(observation, deterministic=True)[0], model.predict(observation, deterministic=True)[0], atol=1e-6
    )
    for name, value in _stored(buffer).items():
        np.testing.assert_array_equal(_stored(loaded.replay_buffer)[name], value, err_msg=name)
    set_random_seed(3)
    expected = buffer.sample(16, env=None).rewards.numpy()
    set_random_seed(3)
    np.testing.assert_array_equal(loaded.replay_buffer.sample(16, env=None).rewards.numpy(), expected)
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps >= 300 - n_envs
    model.get_env().close()


PRIORITIZED = [PrioritizedReplayBuffer, PrioritizedDictReplayBuffer, PrioritizedHerReplayBuffer]
REFUSED = [(a, b) for a in ALGOS for b in PRIORITIZED if a != "DDPG" or b is PrioritizedReplayBuffer]


@pytest.mark.parametrize("algo, buffer_class", REFUSED, ids=[f"{a}-{b.__name__}" for a, b in REFUSED])
def test_sbx_is_refused_a_prioritized_buffer_at_its_first_batch(algo, buffer_class):
    model = _model(algo, buffer_class, 1)
    # SBX's jitted losses take no importance weights: training on would be uniform replay in disguise.
    with pytest.raises(TypeError, match=rf"^SBX's {algo} ignores {buffer_class.__name__}'s importance weights"):
        model.learn(150)
    model.get_env().close()


def test_sbx_ddpg_refuses_a_dict_env_in_one_line():
    env = make_env("KukaReachGoal-v0", "ranked", env_kwargs={"max_episode_steps": 50})
    with pytest.raises(ValueError, match=r"^sbx's DDPG has no MultiInputPolicy \(it has MlpPolicy\)$"):
        build_model("ddpg", env, "ranked", {"learning_starts": 100}, her=True, backend="sbx")
    env.close()


@pytest.mark.parametrize(
    "variant, hyperparams, message",
    [
        ("per", {}, r"^variant per \(PER\) needs the sb3 backend"),
        ("ranked", {"optimize_memory_usage": True}, r"^sbx's TD3 takes no optimize_memory_usage$"),
        ("ranked", {"policy_kwargs": "dict(activation_fn=nn.Hardtanh)"}, r"flax has no hardtanh for the sbx backend"),
    ],
)
def test_build_model_refuses_what_sbx_cannot_train(variant, hyperparams, message):
    env = make_env("KukaReach-v0", variant, env_kwargs={"max_episode_steps": 50})
    with pytest.raises(ValueError, match=message):
        build_model("td3", env, variant, hyperparams, backend="sbx")
    env.close()


def test_an_rl_zoo3_activation_becomes_flax_s():
    import flax.linen

    env = make_env("KukaReach-v0", "ranked", env_kwargs={"max_episode_steps": 50})
    entry = {"policy_kwargs": "dict(net_arch=[8], activation_fn=nn.Tanh)"}
    assert build_model("td3", env, "ranked", entry, backend="sbx").policy_kwargs["activation_fn"] is flax.linen.tanh
    env.close()


def test_a_run_with_the_hybrid_reward_on_sbx_records_and_resumes_on_it(tmp_path):
    tiny = {"learning_starts": 100, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
    common = dict(algo="td3", variant="paper", eval_episodes=1, checkpoint_every=200, verbose=0)
    train_run(tmp_path / "run", timesteps=300, hyperparams=tiny, backend="sbx", **common)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["backend"] == "sbx" and run["policy_class"] == "sbx.td3.policies.TD3Policy"
    assert run["reward"]["wrapper"] == "HybridRewardWrapper" and run["versions"]["sbx-rl"] == sbx.__version__
    # --resume takes the backend from run.json, as it takes the algorithm: SBX's TD3 loads the model and trains on.
    train_run(tmp_path / "run", timesteps=400, resume=True, **common)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["backend"] == "sbx" and run["trained_timesteps"] == 400


def test_threads_flag_is_set_for_jax_only_where_the_user_left_it(monkeypatch):
    from sb3_hybrid_ddpg.commands.common import use_backend

    monkeypatch.delenv("XLA_FLAGS", raising=False)
    use_backend("sbx", 1)
    assert "intra_op_parallelism_threads=1" in os.environ["XLA_FLAGS"]
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    use_backend("sbx", 1)
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x"
