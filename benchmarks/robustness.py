"""The paper's robustness claim (issue #44): every model the robustness study kept, played on one perturbation grid.

    python benchmarks/robustness.py evaluate            # every kept model x every cell, resumable (a record per model)
    python benchmarks/robustness.py evaluate --study robustness_randomized
    python -m benchmarks.pages                          # docs/robustness.md's fragment and figure (pages/robustness_page.py)

The models are trained by ``benchmarks/run.py --study robustness`` (``studies/robustness.sh``) on the nominal env and
kept in ``results/<study>/runs/<run>/model.zip``. Each is tested on every cell of :data:`CELLS`: the nominal env, each
factor of the env's sensor and actuator model alone at three levels, and :data:`REALISTIC`, all at once. A test
episode is a reach and hold: :data:`TEST_STEPS` steps (5 s) that reaching the target does not end, from the shared
test starts (seeds 10,000 + i: the same target and posture in every cell). Success: the end effector entered the 5 cm
ball; held: it stayed within the radius over the last second. Records: ``results/<study>_grid/<run>.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))


from records import save_evaluation

import grid
from common import RESULTS

#: Test episodes per model and cell, and their length (5 s at the env's 1/30 s control period).
EPISODES = 30
TEST_STEPS = 150
HOLD_TIME = 1.0
RADII = {"5 cm": 0.05, "2 cm": 0.02}
#: Each factor alone, at three levels (env keywords; envs/realism.py documents each).
FACTORS: dict[str, list[Any]] = {
    "joint_position_noise": [0.0005, 0.002, 0.005],
    "target_noise": [0.002, 0.005, 0.01],
    "target_bias": [0.005, 0.01, 0.02],
    "action_latency": [1, 2, 3],
    "actuator_noise": [0.05, 0.1, 0.2],
    "n_substeps": [3, 4, 6],
    "link_mass_scale": [[1.15, 1.15], [1.3, 1.3], [1.6, 1.6]],
    "position_gain_scale": [[0.8, 0.8], [0.6, 0.6], [0.4, 0.4]],
    "max_force_scale": [[0.5, 0.5], [0.25, 0.25], [0.1, 0.1]],
}
#: Everything at once, as a real iiwa with a depth camera and a 30 Hz policy loop has it (the env's preset).
REALISTIC: dict[str, Any] = {"arm_preset": "realistic"}
CELLS: dict[str, dict[str, Any]] = {
    "nominal": {},
    **{f"{factor}={json.dumps(level)}": {factor: level} for factor, levels in FACTORS.items() for level in levels},
    "realistic": REALISTIC,
}


def evaluate_model(job: dict[str, Any]) -> dict[str, Any]:
    """Play one kept model on every cell: per cell, the summary figures and each episode's final error, success and
    the farthest it strayed over the last second."""
    import torch

    from sb3_hybrid_ddpg.evaluation import evaluate, load_model
    from sb3_hybrid_ddpg.factory import make_env

    torch.set_num_threads(1)
    env = make_env(job["env_id"], "original", env_kwargs=job["observation"])  # a HER model loads with its env
    model = load_model(job["model"], job["algo"], env)  # with its observation statistics, where it normalised
    env.close()  # the model keeps what it acts with: its spaces and the statistics
    cells = {}
    for cell, options in CELLS.items():
        # What the policy observes stays as it trained (the pending actions it was shown), whatever the cell.
        kwargs = {"max_episode_steps": TEST_STEPS, "end_on_success": False, **options, **job["observation"]}
        result = evaluate(
            model,
            job["env_id"],
            n_episodes=job["episodes"],
            env_kwargs=kwargs,
            hold_time=HOLD_TIME,
            hold_radius=RADII["5 cm"],
            keep_episodes=True,
        )
        episodes = result.pop("per_episode")
        cells[cell] = {
            **result,
            "final_error": [e["final_error"] for e in episodes],
            "hold_distance": [e["hold_distance"] for e in episodes],
            "reached": [e["time_to_reach"] is not None for e in episodes],
        }
    return {k: job[k] for k in ("method", "algo", "env_id", "seed", "episodes", "observation")} | {"cells": cells}


def observation_of(method: str) -> dict[str, Any]:
    """The keywords that shape what a method's policy observes (``observe_actions``, from its env's settings)."""
    from jobs import KUKA, job, observation_kwargs

    return observation_kwargs(job(KUKA, method, 0)["env_kwargs"])


def jobs(study: str, episodes: int) -> list[dict[str, Any]]:
    """One job per finished training record of ``study`` whose model is kept."""
    found = []
    for path in sorted((RESULTS / study).glob("*.json")):
        record = json.loads(path.read_text())
        model = RESULTS / study / "runs" / path.stem / "model.zip"
        if path.name == "meta.json" or not record.get("finished") or not model.is_file():
            continue
        found.append(
            {
                "name": path.stem,
                "model": str(model),
                "episodes": episodes,
                "observation": observation_of(record["method"]),
                **{k: record[k] for k in ("method", "algo", "env_id", "seed")},
            }
        )
    return found


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["evaluate"])
    parser.add_argument("--study", default="robustness", help="the training study whose kept models to play")
    parser.add_argument("--episodes", type=int, default=EPISODES, help="test episodes per model and cell")
    grid.add_arguments(parser)
    args = parser.parse_args(argv)
    todo = jobs(args.study, args.episodes)
    if not todo:
        raise SystemExit(f"no kept model in {RESULTS / args.study}/runs: train the study first")
    failed = grid.run_grid(
        evaluate_model, todo, RESULTS / f"{args.study}_grid", args.address, args.workers, save=save_evaluation
    )
    if failed:
        raise SystemExit(f"{failed} models failed; run the command again to retry them")


if __name__ == "__main__":
    main()
