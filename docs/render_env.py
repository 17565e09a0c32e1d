"""Render the image of docs/env.md: python docs/render_env.py [PATH] (default: docs/img/kuka_reach.png)"""

import sys
from pathlib import Path

import gymnasium as gym
from PIL import Image

import sb3_hybrid_ddpg  # noqa: F401

path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "img" / "kuka_reach.png"
env = gym.make("KukaReach-v0", render_mode="rgb_array", render_width=480, render_height=360)
env.reset(seed=0)
Image.fromarray(env.render()).save(path)
env.close()
