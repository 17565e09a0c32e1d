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
