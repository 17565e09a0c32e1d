"""Learning curve of one (algo, variant, seed): test success every --eval-every steps, saved as JSON.

python benchmarks/learning_curve.py --variant potential --seed 0 --timesteps 30000 --out runs/curves
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from stable_baselines3.common.callbacks import BaseCallback

from sb3_hybrid_ddpg.training import build_model, evaluate, load_hyperparams, make_env, reward_kwargs_of, save_json


class EvalEvery(BaseCallback):
    def __init__(self, every: int, episodes: int, env_kwargs: dict, path: Path, meta: dict) -> None:
        super().__init__()
        self.every, self.episodes, self.env_kwargs, self.path, self.meta = every, episodes, env_kwargs, path, meta
        self.curve: list[dict] = []
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            result = evaluate(self.model, n_episodes=self.episodes, env_kwargs=self.env_kwargs)
            result.update(timesteps=self.num_timesteps, wall_s=time.perf_counter() - self.start)
            self.curve.append(result)
            print(self.meta["variant"], self.meta["seed"], result["timesteps"], result["success_rate"], flush=True)
            save_json(self.path, {**self.meta, "curve": self.curve})
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--algo", default="ddpg")
    parser.add_argument("--variant", default="potential")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", type=int, default=30000)
    parser.add_argument("--eval-every", type=int, default=2500)
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--out", type=Path, default=Path("runs/curves"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    hp = load_hyperparams(args.algo)
    env_kwargs = hp.get("env_kwargs", {})
    env = make_env(
        "KukaReach-v0", args.variant, seed=args.seed, env_kwargs=env_kwargs, reward_kwargs=reward_kwargs_of(hp)
    )
    model = build_model(args.algo, env, args.variant, hp, seed=args.seed)
    meta = {"algo": args.algo, "variant": args.variant, "seed": args.seed}
    path = args.out / f"{args.algo}_{args.variant}_{args.seed}.json"
    model.learn(args.timesteps, callback=EvalEvery(args.eval_every, args.eval_episodes, env_kwargs, path, meta))


if __name__ == "__main__":
    main()
