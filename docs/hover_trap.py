"""Print the hover-trap table of docs/reward.md: python docs/hover_trap.py"""

import gymnasium as gym
import numpy as np

import sb3_hybrid_ddpg  # noqa: F401
from sb3_hybrid_ddpg import HybridRewardWrapper


def step_reward(wrapper, d, previous, success=False):
    terms = wrapper.reward_terms(np.asarray(d), np.asarray(previous), np.asarray(success), np.asarray(success))
    return float(sum(terms.values()))


print("| zone_shaping | gamma | hover at 7 cm for ever | step to 4 cm and finish | prefers |")
print("| --- | --- | --- | --- | --- |")
for shaping in ("paper", "potential"):
    for gamma in (0.95, 0.97, 0.98, 0.99):
        wrapper = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping=shaping, gamma=gamma)
        hover = step_reward(wrapper, 0.07, 0.07) / (1 - gamma)
        finish = step_reward(wrapper, 0.04, 0.07, success=True)
        wrapper.close()
        print(f"| {shaping} | {gamma} | {hover:.2f} | {finish:.2f} | {'hovering' if hover > finish else 'finishing'} |")
wrapper = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping="paper")
threshold = 1 - step_reward(wrapper, 0.07, 0.07) / step_reward(wrapper, 0.04, 0.07, True)
print(f"\nPaper constants: hovering wins for gamma > {threshold:.4f}")
wrapper.close()
