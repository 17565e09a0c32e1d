import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


# Both build in the checkout (build/, *.egg-info): one pytest -n worker runs them, one after the other.
@pytest.mark.xdist_group("builds")
def test_wheel_installs_into_a_fresh_venv_and_makes_the_env(tmp_path):
    wheel_dir = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", wheel_dir, ROOT],
        check=True,
    )
    (wheel,) = wheel_dir.glob("sb3_hybrid_ddpg-*.whl")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", wheel], check=True)
    site = Path(
        subprocess.run(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    # The wheel ships the env as sb3_hybrid_ddpg/envs, never as a generic top-level "envs".
    assert (site / "sb3_hybrid_ddpg" / "envs" / "kuka_reach.py").is_file()
    assert (site / "sb3_hybrid_ddpg" / "py.typed").is_file()
    assert not (site / "envs").exists()
    # Dependencies come from this interpreter's site-packages, appended after the fresh venv's own.
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    code = (
        "import gymnasium as gym, sb3_hybrid_ddpg; env = gym.make('KukaReach-v0'); env.reset(seed=0); "
        "print(sb3_hybrid_ddpg.__file__); print(env.step(env.action_space.sample())[0].shape)"
    )
    out = subprocess.run([python, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path).stdout
    file_line, shape_line = out.strip().splitlines()[-2:]
    assert file_line.startswith(str(site))
    assert shape_line == "(23,)"


def test_the_engine_and_mujoco_come_only_with_an_extra():
    from importlib import metadata

    requirements = metadata.requires("sb3-hybrid-ddpg") or []
    names = {r.split(";")[0].split("[")[0].split(">")[0].split("<")[0].split("=")[0].strip(): r for r in requirements}
    optional = {"ray", "mujoco", "gymnasium-robotics", "panda-gym"}
    assert optional <= set(names)
    for name in optional:
        assert 'extra == "bench"' in names[name], names[name]
