"""Render the image of docs/env.md: python docs/render_env.py"""

from pathlib import Path

import gymnasium as gym
from PIL import Image

import sb3_hybrid_ddpg  # noqa: F401

env = gym.make("KukaReach-v0", render_mode="rgb_array", render_width=480, render_height=360)
env.reset(seed=0)
Image.fromarray(env.render()).save(Path(__file__).parent / "img" / "kuka_reach.png")
env.close()
