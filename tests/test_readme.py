"""Every Python block of the README runs, so the README cannot rot."""

import re
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)


def test_readme_has_python_blocks():
    assert BLOCKS


@pytest.mark.parametrize("block", BLOCKS)
def test_readme_block_runs(block):
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    if "model" in namespace:
        assert namespace["model"].num_timesteps > 0


ROOT = Path(__file__).resolve().parents[1]
#: Pages that benchmark scripts write (and their fragments): every figure in them comes from a stored record.
GENERATED = {"benchmarks.md", "generalization.md", "tuning_study.md"}
#: What a measured figure looks like when typed: a decimal percentage, a spread, a p-value, a ratio, a time per step.
TYPED_FIGURE = re.compile(
    r"\d+\.\d+ ?%|% ?± ?\d|± ?\d+(\.\d+)? ?%|\bp = 0\.\d|\d\.\d+\u00d7|\d\.\d+ ?x\b|\d+(\.\d+)? ?ms\b"
)
HAND_WRITTEN = [
    ROOT / "README.md",
    *(page for page in sorted((ROOT / "docs").glob("*.md")) if page.name not in GENERATED),
    *sorted((ROOT / "hyperparams").glob("*.yml")),
    *sorted((ROOT / "sb3_hybrid_ddpg").rglob("*.py")),
    *sorted((ROOT / "envs").rglob("*.py")),
]


@pytest.mark.parametrize("path", HAND_WRITTEN, ids=lambda path: str(path.relative_to(ROOT)))
def test_no_measured_figure_is_typed_by_hand(path):
    """Docs, YAML comments and docstrings link to (or include) the generated section instead of copying its figures,
    which drift when the study is rerun (issue #24)."""
    typed = [line for line in path.read_text().splitlines() if TYPED_FIGURE.search(line)]
    assert not typed, f"{path.name}: measured figures typed by hand, link to the generated section: {typed}"
