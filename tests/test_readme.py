"""Every Python block of the README runs, so the README cannot rot."""

import re
from pathlib import Path

import numpy as np
import pytest

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)


def test_readme_has_python_blocks():
    assert BLOCKS


#: The first example's full run (25,000 env steps, minutes): the tests train 300.
FULL_RUN = "model.learn(25_000, progress_bar=True)"


@pytest.mark.parametrize("block", BLOCKS)
def test_readme_block_runs(block):
    namespace: dict = {}
    exec(compile(block.replace(FULL_RUN, "model.learn(300, progress_bar=True)"), "README.md", "exec"), namespace)
    if "model" in namespace:
        assert namespace["model"].num_timesteps > 0


def test_the_first_example_trains_the_shipped_kuka_entry():
    """The README's first example is the best measured configuration: the shipped KukaReach-v0 entry, key by key."""
    import yaml

    entry = yaml.safe_load((Path(__file__).resolve().parents[1] / "hyperparams" / "ddpg.yml").read_text())
    entry = entry["KukaReach-v0"]
    assert FULL_RUN in BLOCKS[0] and entry["n_timesteps"] == 25_000
    namespace: dict = {}
    exec(compile(BLOCKS[0].replace(FULL_RUN, ""), "README.md", "exec"), namespace)
    model, env = namespace["model"], namespace["env"]
    for key in ("gamma", "learning_rate", "buffer_size", "batch_size", "learning_starts", "tau", "gradient_steps"):
        assert getattr(model, key) == entry[key], key
    assert model.train_freq.frequency == entry["train_freq"]
    assert model.replay_buffer_kwargs == entry["replay_buffer_kwargs"]
    assert entry["replay_buffer_class"].endswith(type(model.replay_buffer).__name__)
    assert model.policy_kwargs["net_arch"] == entry["policy_kwargs"]["net_arch"]
    assert entry["noise_type"] == "normal" and np.all(model.action_noise._sigma == entry["noise_std"])
    assert env.spec.max_episode_steps == entry["env_kwargs"]["max_episode_steps"]


ROOT = Path(__file__).resolve().parents[1]
#: What a measured figure looks like when typed: a decimal percentage, a spread, a p-value, a ratio, a time per step;
#: and the worded claims: a count of seeds, an IQM, a probability of improvement, a success rate as an integer
#: percentage ("reaches 95 %" is a threshold, not a measurement, and passes).
TYPED_FIGURE = re.compile(
    r"\d+\.\d+ ?%|% ?± ?\d|± ?\d+(\.\d+)? ?%|\bp = 0\.\d|\d\.\d+\u00d7|\d\.\d+ ?x\b|\d+(\.\d+)? ?ms\b"
    r"|\b\d+ ?(/|of) ?\d+ seeds\b|\bIQM (of )?\d|P\([^)]*\) ?(=|≈|of)? ?0\.\d"
    r"|(final success|success rate|test success)( IQM)?( of| at| was| is)? \d+ ?%"
)
HAND_WRITTEN = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),  # hand-written, every one: the figures are in docs/generated/
    *sorted((ROOT / "hyperparams").glob("*.yml")),
    *sorted((ROOT / "sb3_hybrid_ddpg").rglob("*.py")),
    *sorted((ROOT / "envs").rglob("*.py")),
]


@pytest.mark.parametrize(
    "line, typed",
    [
        ("DDPG + HER reached 95 % on 10/10 seeds", True),
        ("7 of 10 seeds collapsed", True),
        ("IQM 8,333 env steps", True),
        ("P(fewer) = 0.83", True),
        ("its final success 93 % over seeds", True),
        ("a ratio of 2.31x", True),
        ("the entry reaches 95 % in fewer steps", False),
        ("10 seeds for each method, 5 for the rest", False),
    ],
)
def test_the_typed_figure_guard_tells_claims_from_settings(line, typed):
    assert bool(TYPED_FIGURE.search(line)) is typed


@pytest.mark.parametrize("path", HAND_WRITTEN, ids=lambda path: str(path.relative_to(ROOT)))
def test_no_measured_figure_is_typed_by_hand(path):
    """Docs, YAML comments and docstrings link to (or include) the generated section instead of copying its figures,
    which drift when the study is rerun (issue #24)."""
    typed = [line for line in path.read_text().splitlines() if TYPED_FIGURE.search(line)]
    assert not typed, f"{path.name}: measured figures typed by hand, link to the generated section: {typed}"


# --- issue #41: docs that disagreed with the code ---------------------------------------------------------------


def test_the_env_image_is_what_render_env_draws_today(tmp_path):
    """docs/img/kuka_reach.png showed the old green target; the page's caption and the env show the red sphere."""
    import subprocess
    import sys

    import numpy as np
    from PIL import Image

    fresh = tmp_path / "kuka_reach.png"
    subprocess.run([sys.executable, str(ROOT / "docs" / "render_env.py"), str(fresh)], check=True)
    shipped = np.asarray(Image.open(ROOT / "docs" / "img" / "kuka_reach.png"))
    assert np.array_equal(shipped, np.asarray(Image.open(fresh)))


def test_the_api_page_titles_every_object_by_the_name_it_imports_under():
    """docs/api.md titled the env classes `envs.kuka_reach.…`, which does not import after install."""
    import importlib

    page = (ROOT / "docs" / "api.md").read_text()
    objects = re.findall(r"^::: (\S+)\n((?:    .*\n)*)", page, flags=re.MULTILINE)
    assert objects
    for path, options in objects:
        heading = re.search(r'heading: "([^"]+)"', options)
        name = heading.group(1) if heading else path
        module, _, attribute = name.rpartition(".")
        assert name.startswith("sb3_hybrid_ddpg."), name
        assert hasattr(importlib.import_module(module), attribute), name


def test_the_messages_docs_buffer_quotes_are_the_ones_printed(tmp_path, capsys):
    """docs/buffer.md quoted an n_steps message the command line does not print."""
    from stable_baselines3 import DDPG

    from sb3_hybrid_ddpg import RewardRankedReplayBuffer
    from sb3_hybrid_ddpg.cli import main

    page = " ".join((ROOT / "docs" / "buffer.md").read_text().split())
    with pytest.raises(ValueError) as library:
        DDPG("MlpPolicy", "Pendulum-v1", replay_buffer_class=RewardRankedReplayBuffer,
             replay_buffer_kwargs={"n_steps": 3}, buffer_size=100)  # fmt: skip
    assert f"`ValueError: {library.value}`" in page
    with pytest.raises(SystemExit):
        main(["train", "--hyperparams", '{"n_steps": 3}', "--output-dir", str(tmp_path / "run")])
    assert f"`{capsys.readouterr().err.strip()}`" in page
