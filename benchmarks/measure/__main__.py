"""The measurements, one door: ``python -m benchmarks.measure NAME [options]`` (``--help`` after NAME: its own).

Each NAME is a script of this folder (``env_throughput``, ``buffer_throughput``, ``her_throughput``,
``per_throughput``, ``her_priorities``, ``step_profile``, ``actor_latency``, ``train_speed``, ``dependency_count``):
it measures, prints and saves its record in ``benchmarks/results/``; its page section is beside it, written by
``python -m benchmarks.pages``.
"""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent)]  # the measurements import the run wing's common by name
NAMES = sorted(p.stem for p in HERE.glob("*.py") if p.stem != "__main__")


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in NAMES:
        raise SystemExit(f"usage: python -m benchmarks.measure NAME [options]; NAME one of: {', '.join(NAMES)}")
    name = sys.argv.pop(1)
    sys.argv[0] = f"benchmarks.measure {name}"  # the usage line of its --help
    runpy.run_module(name, run_name="__main__")


if __name__ == "__main__":
    main()
