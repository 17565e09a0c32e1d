"""benchmarks/measure/her_priorities.py: what prioritized HER's priorities carry, from a run folder's model."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from scipy import stats
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.her import HerReplayBuffer

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path[:0] = [str(BENCHMARKS / "measure"), str(BENCHMARKS)]

import her_priorities  # noqa: E402

PER = {"alpha": 0.6, "epsilon": 1e-6, "loss_adjusted": False}

import sb3_hybrid_ddpg  # noqa: E402, F401  (registers KukaReachGoal-v0)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A run folder as the grid leaves it: DDPG + HER on a 10-step goal reach, its model and run.json."""
    folder = tmp_path_factory.mktemp("run")
    hyperparams = {"replay_buffer_kwargs": {"n_sampled_goal": 4}, "env_kwargs": {"max_episode_steps": 10}}
    env = make_vec_env("KukaReachGoal-v0", env_kwargs=hyperparams["env_kwargs"], seed=0)
    model = DDPG(
        "MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, learning_starts=30,
        replay_buffer_kwargs=hyperparams["replay_buffer_kwargs"], policy_kwargs={"net_arch": [16]}, batch_size=32,
        seed=0,
    )  # fmt: skip
    model.learn(100)
    model.save(folder / "model")
    info = {"env_id": "KukaReachGoal-v0", "algo": "ddpg", "seed": 3, "hyperparams": hyperparams}
    (folder / "run.json").write_text(json.dumps(info))
    return folder


def test_the_model_plays_into_a_her_buffer_without_learning(run: Path) -> None:
    saved = load_from_zip_file(run / "model.zip")[1]["policy"]
    model = her_priorities.play(run, 60)
    assert type(model.replay_buffer) is HerReplayBuffer and model.replay_buffer.full  # 60 steps, no more
    assert all(th.equal(saved[k], v) for k, v in model.policy.state_dict().items())  # no gradient step
    assert len(model.ep_success_buffer) == 6  # six 10-step episodes played


def test_two_draws_agree_exactly_without_relabelling_and_not_with_it(run: Path) -> None:
    model = her_priorities.play(run, 60)
    relabelled = her_priorities.draw(model, 40, np.random.default_rng(0), PER)
    model.replay_buffer.her_ratio = 0.0  # every sample keeps its own goal: the priority is the transition's alone
    own = her_priorities.draw(model, 40, np.random.default_rng(0), PER)
    assert np.array_equal(own["first"], own["second"])
    # Each |TD| is its own transition's: against SB3's own real samples of the same transitions, in their order.
    flat = np.arange(0, 60, 3)
    real = model.replay_buffer._get_real_samples(*np.unravel_index(flat, model.replay_buffer.ep_length.shape))
    mine = her_priorities._relabelled_td(model, flat, np.random.default_rng(5))
    assert np.allclose(mine, her_priorities._td(model, real))
    model.replay_buffer.her_ratio = 0.8  # 16 of the 20 relabelled: the other 4 keep their own goal and |TD|
    mine = her_priorities._relabelled_td(model, flat, np.random.default_rng(5))
    assert np.isclose(mine, her_priorities._td(model, real)).sum() >= 4
    assert her_priorities.figures(own)["rank_correlation"] == pytest.approx(1.0)
    assert not np.array_equal(relabelled["first"], relabelled["second"])
    assert her_priorities.figures(relabelled)["rank_correlation"] < 1.0
    assert len(own["first"]) == 40 and own["moving"].dtype == bool


def test_the_figures_of_known_draws() -> None:
    moving, td = np.array([True, False, False, False]), np.array([0.5, 2.0, 3.0, 0.1])
    with pytest.warns(stats.ConstantInputWarning):  # equal priorities have no order to agree on
        even = her_priorities.figures(
            {"first": np.ones(4), "second": np.array([1.0, 3, 2, 4]), "td": td, "moving": moving}
        )
    assert (
        even["spread"] == 1.0 and even["moving_uniform"] == even["moving_per"] == 0.25 and even["td_above_one"] == 0.5
    )
    assert np.isnan(even["rank_correlation"])
    one = her_priorities.figures(
        {"first": np.array([3.0, 1, 0, 0]), "second": np.arange(4.0), "td": td, "moving": moving}
    )
    assert one["spread"] == pytest.approx(16 / 40) and one["moving_per"] == pytest.approx(0.75)
    assert one["rank_correlation"] < 0  # the first draw falls where the second rises


def test_the_section_shows_each_method_and_answers_for_the_first(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(her_priorities, "RESULTS", tmp_path)
    assert her_priorities.priorities_section([]) == []  # nothing measured: no section
    rows = [
        {"method": m, "seed": s, "rank_correlation": 0.2 + s / 10, "spread": 0.8, "moving_uniform": 0.1,
         "moving_per": 0.3, "td_above_one": 0.05, "success": 0.5 if s else None}
        for m in ("ddpg_her_per", "ddpg_her") for s in range(3)
    ]  # fmt: skip
    data = {"study": "replay", "task": "PandaPush-v3", "methods": ["ddpg_her_per", "ddpg_her"], "steps": 10000}
    data |= {"transitions": 4096, "commit": "abc1234", "per": {"alpha": 0.6, "epsilon": 1e-6}, "runs": rows}
    (tmp_path / "her_priorities.json").write_text(json.dumps(data))
    answers: list = []
    text = "\n".join(her_priorities.priorities_section(answers))
    assert (
        "| `ddpg_her_per` | 3 | 0.30 [0.20, 0.40] | 0.80 [0.80, 0.80] | 10 % [10, 10] | 30 % [30, 30] | 5 % [5, 5] |"
        in text
    )
    assert "| 50 % [50, 50] |" in text  # the one run without a success rate left out
    assert "--methods ddpg_her_per ddpg_her --steps 10000 --transitions 4096" in text
    said = "a rank correlation of 0.30; drawn by those priorities, 30 % of the transitions have the object moving, "
    said += "against 10 %"
    assert said in answers[0][1] and "With `ddpg_her_per`'s final critics, two draws" in text
    assert "(LAP) draws" not in text  # no loss-adjusted run
    rows += [{**rows[0], "method": "ddpg_her_per:loss_adjusted=true", "loss_adjusted": True, "spread": 0.9}]
    data["methods"].append("ddpg_her_per:loss_adjusted=true")
    (tmp_path / "her_priorities.json").write_text(json.dumps(data))
    text = "\n".join(her_priorities.priorities_section([]))
    assert (
        "`ddpg_her_per:loss_adjusted=true` (LAP) draws with a spread of 0.90: 5 % of its TD errors lie outside" in text
    )


def test_a_run_measures_the_same_twice(run: Path) -> None:
    measured = [
        her_priorities.figures(her_priorities.draw(her_priorities.play(run, 60), 40, np.random.default_rng(3), PER))
        for _ in range(2)
    ]
    assert measured[0] == measured[1]


def test_each_run_is_drawn_by_its_own_priority(run: Path, tmp_path: Path) -> None:
    td = np.array([0.0, 0.5, 1.0, 4.0])
    assert np.allclose(her_priorities.priorities(td, PER), (td + 1e-6) ** 0.6)
    lap = {**PER, "loss_adjusted": True}
    assert np.array_equal(her_priorities.priorities(td, lap), [1.0, 1.0, 1.0, 4.0**0.6])
    assert her_priorities.constants_of(run) == PER  # a uniform run: PER's defaults
    (tmp_path / "run.json").write_text(json.dumps({"buffer": {"kwargs": {"alpha": 0.7, "loss_adjusted": True}}}))
    assert her_priorities.constants_of(tmp_path) == {"alpha": 0.7, "epsilon": 1e-6, "loss_adjusted": True}
    drawn = her_priorities.draw(her_priorities.play(run, 60), 40, np.random.default_rng(0), lap)
    assert np.array_equal(drawn["first"], her_priorities.priorities(drawn["td"], lap)) and drawn["first"].min() >= 1
