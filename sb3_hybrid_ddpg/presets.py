"""The hybrid reward's named constant sets (``HybridRewardWrapper(env, preset=...)``)."""

from __future__ import annotations

from typing import Any

#: Named sets of the reward's constants (``HybridRewardWrapper(env, preset=...)``); a keyword passed as well wins.
#: ``"paper"``: §4.1's constants (with gamma 0.98, the default block's discount in the shipped YAML files), the default.
#: ``"kuka-tuned"``: the reward-constant study on ``KukaReach-v0``
#: (``docs/tuning_study.md``: 25 TPE and 25 random-search trials of 3 seeds x 15k steps, DDPG, potential shaping,
#: ranked buffer): random-search trial 14, the best of the four best trials retrained on 5 held-out seeds, as good as
#: -d + ranked and far above the paper's constants (``docs/tuning_study.md``, "Held-out seeds").
#: Use it with ``zone_shaping="potential"``, DDPG's ``gamma`` equal to the preset's and the trial's ranked-buffer
#: constants, as the comment of ``hyperparams/ddpg.yml`` shows.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "sparse_reward": 30.0,
        "direction_reward": 0.003,
        "zone1_reward": 1.0,
        "zone2_reward": 5.0,
        "zone1_radius": 0.1,
        "zone2_radius": 0.05,
        "gamma": 0.98,
    },
    "kuka-tuned": {
        "sparse_reward": 1.87460794,
        "direction_reward": 0.00015127,
        "zone1_reward": 0.60671728,
        "zone2_reward": 0.89103757,
        "zone1_radius": 0.08286119,
        "zone2_radius": 0.05781201,
        "gamma": 0.92031384,
    },
}
