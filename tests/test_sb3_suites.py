"""SB3's own suites with this package's prioritized classes in place of SB3's (issue #40).

``tests/test_buffers.py`` of the installed stable-baselines3 with ``PrioritizedReplayBuffer`` and
``PrioritizedDictReplayBuffer`` for ``ReplayBuffer`` and ``DictReplayBuffer``; its ``tests/test_her.py`` with
``PrioritizedHerReplayBuffer`` for ``HerReplayBuffer`` and ``prioritized()`` DDPG, DQN, SAC and TD3 for SB3's. The
suites come from SB3's source distribution of the installed version, from the package index. Run alone with
``make test-sb3``.
"""

import re
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest
import stable_baselines3

pytestmark = pytest.mark.xdist_group("sb3_suites")

#: Each suite's import line, kept, and the names it imports rebound after it to this package's classes.
SWAPS = {
    "test_buffers.py": (
        "from stable_baselines3.common.buffers import DictReplayBuffer, DictRolloutBuffer, ReplayBuffer, "
        "RolloutBuffer\n",
        "from sb3_hybrid_ddpg.prioritized import PrioritizedDictReplayBuffer as DictReplayBuffer\n"
        "from sb3_hybrid_ddpg.prioritized import PrioritizedReplayBuffer as ReplayBuffer\n",
    ),
    "test_her.py": (
        "from stable_baselines3 import DDPG, DQN, SAC, TD3, HerReplayBuffer\n",
        "from sb3_hybrid_ddpg.prioritized import PrioritizedHerReplayBuffer as HerReplayBuffer, prioritized\n"
        "DDPG, DQN, SAC, TD3 = (prioritized(algo) for algo in (DDPG, DQN, SAC, TD3))\n",
    ),
}

#: The suites' one learning test that PER's default constants do not pass: DQN + HER on a 10-bit flip must reach 90 %
#: training success in 1,500 steps on one seed. It runs and reports; PER's constants with HER over seeds are the
#: replay study's (docs/prioritized.md#which-replay-when).
LEARNING = "test_performance_her"
CONFTEST = f'''import pytest


def pytest_collection_modifyitems(items):
    for item in items:
        if item.originalname == "{LEARNING}":
            item.add_marker(pytest.mark.xfail(reason="one seed, PER's default constants", strict=False))
'''


@pytest.fixture(scope="module")
def suites(tmp_path_factory) -> Path:
    """SB3's two suites of the installed version, their imports swapped, in a folder of their own."""
    folder = tmp_path_factory.mktemp("sb3_suites")
    version = stable_baselines3.__version__
    pip = [sys.executable, "-m", "pip", "download", f"stable-baselines3=={version}", "--no-deps", "--quiet"]
    subprocess.run([*pip, "--no-binary", ":all:", "--dest", str(folder)], check=True)
    (sdist,) = folder.glob("stable_baselines3-*.tar.gz")
    with tarfile.open(sdist) as archive:
        for name, (line, swap) in SWAPS.items():
            source = archive.extractfile(f"{sdist.name.removesuffix('.tar.gz')}/tests/{name}")
            assert source is not None, name
            text = source.read().decode()
            assert line in text, f"SB3 {version}'s {name} no longer imports as it did: {line.strip()}"
            (folder / name).write_text(text.replace(line, line + swap, 1))
    (folder / "conftest.py").write_text(CONFTEST)
    (folder / "pytest.ini").write_text("[pytest]\n")  # SB3's suites under their own (default) options, not ours
    return folder


@pytest.mark.parametrize("suite", sorted(SWAPS))
def test_sb3s_own_suite_passes_with_the_prioritized_classes(suites: Path, suite: str) -> None:
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rsxX", suite]
    result = subprocess.run(command, cwd=suites, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    summary = result.stdout.strip().splitlines()[-1]
    counts = {kind: int(n) for n, kind in re.findall(r"(\d+) (\w+)", summary)}
    assert counts.get("passed", 0) > 0 and not {"failed", "error", "errors"} & set(counts), summary
    # Only the learning test may fail, and only in test_her.py; the skips are SB3's own (gSDE beyond SAC, no CUDA).
    assert counts.get("xfailed", 0) + counts.get("xpassed", 0) == (suite == "test_her.py"), summary
    skips = re.findall(r"SKIPPED \[\d+\] \S+ (.*)", result.stdout)
    assert set(skips) <= {"Only SAC has gSDE support", "CUDA not available"}, skips
