"""How many distributions ``pip install`` resolves for this package's core and extras, against SB3's own.

    python -m benchmarks.measure dependency_count [--ref HEAD] [--ref 3f807b3]

For each git ref, the wheel is built from that commit (``git archive``), then ``pip install --dry-run --report``
resolves it, and each extra, into an empty virtual environment from the package index, as ``pip install
sb3-hybrid-ddpg`` would; ``stable-baselines3`` of the same index is the reference. torch's GPU libraries
(``nvidia-*``, ``cuda-*``, ``triton``, which a CPU build of torch does not pull) are counted apart. Writes
``results/dependency_count.json``; its table (:func:`dependency_section`) is ``docs/generated/dependencies.md``, which
docs/install.md includes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

from common import RESULTS, run_metadata, table_head

ROOT = Path(__file__).resolve().parents[2]
GPU_PREFIXES = ("nvidia", "cuda", "triton")
EXTRAS = ["", "[extra]", "[tune]", "[zoo]", "[bench]"]


def resolve(python: Path, spec: str, folder: Path) -> dict[str, int]:
    report = folder / "report.json"
    subprocess.run(
        [python, "-m", "pip", "install", "-q", "--dry-run", "--ignore-installed", "--report", report, spec],
        check=True,
        capture_output=True,
    )
    names = [item["metadata"]["name"].lower() for item in json.loads(report.read_text())["install"]]
    gpu = [name for name in names if name.startswith(GPU_PREFIXES)]
    return {"all": len(names), "without_gpu_libraries": len(names) - len(gpu)}


def wheel_of(ref: str, folder: Path) -> Path:
    source = folder / "src"
    source.mkdir()
    archive = subprocess.run(["git", "-C", ROOT, "archive", ref], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", source], input=archive, check=True)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", folder, source],
        check=True,
        capture_output=True,
    )
    (wheel,) = folder.glob("sb3_hybrid_ddpg-*.whl")
    return wheel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ref", action="append", help="git refs to count (default: HEAD)")
    args = parser.parse_args()
    refs = args.ref or ["HEAD"]
    counts: dict[str, dict[str, dict[str, int]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        venv.create(folder / "venv", with_pip=True)
        python = folder / "venv" / "bin" / "python"
        counts["stable-baselines3"] = {"": resolve(python, "stable-baselines3", folder)}
        for ref in refs:
            commit = subprocess.run(
                ["git", "-C", ROOT, "rev-parse", "--short", ref], check=True, capture_output=True, text=True
            ).stdout.strip()
            (folder / commit).mkdir()
            wheel = wheel_of(commit, folder / commit)
            counts[f"sb3-hybrid-ddpg@{commit}"] = {
                extra: resolve(python, f"{wheel}{extra}", folder) for extra in EXTRAS if extra == "" or ref == refs[0]
            }
    for name, by_extra in counts.items():
        for extra, count in by_extra.items():
            print(
                f"{name}{extra}: {count['all']} distributions, {count['without_gpu_libraries']} without torch's GPU libraries"
            )
    RESULTS.mkdir(exist_ok=True)
    record = {**run_metadata(), "refs": refs, "counts": counts}
    (RESULTS / "dependency_count.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {RESULTS / 'dependency_count.json'}")


def dependency_section() -> list[str]:
    """docs/generated/dependencies.md (``python -m benchmarks.pages``): the counts of the stored record."""
    data = json.loads((RESULTS / "dependency_count.json").read_text())
    rows = table_head("| what `pip install` resolves | distributions | without torch's GPU libraries |")
    for name, by_extra in data["counts"].items():
        for extra, count in by_extra.items():
            rows.append(f"| `{name}{extra}` | {count['all']} | {count['without_gpu_libraries']} |")
    refs = " ".join(f"--ref {r}" for r in data["refs"])
    return [
        *rows,
        "",
        f"Measured by `python -m benchmarks.measure dependency_count {refs}` at commit {data['commit']}.",
        "",
    ]


if __name__ == "__main__":
    main()
