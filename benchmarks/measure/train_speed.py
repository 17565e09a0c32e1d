"""``make train``'s wall time at this commit against another (issue #44: "make train no slower than now").

    python -m benchmarks.measure train_speed --against c15a450 [--timesteps 5000] [--repeats 5]

Each repeat runs ``python -m sb3_hybrid_ddpg train`` (the shipped KukaReach-v0 entry, seed 0, one thread) once in
this checkout and once in a ``git worktree`` of REF, in alternating order, so that machine noise hits both alike;
the figure is the median over repeats of the per-repeat ratio (this commit's seconds over REF's). The seconds are the
whole command's, start-up and the final evaluation included, as a user waits for them. Writes
``results/train_speed_against_<REF>.json``; its page section is :func:`train_speed_section`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from common import RESULTS, Summary, save, table_head

ROOT = RESULTS.parents[1]


def train_seconds(checkout: Path, timesteps: int, out: Path) -> float:
    """One ``train`` in ``checkout`` (its package first on the path: ``-m`` runs from there), in a new folder."""
    command = [sys.executable, "-m", "sb3_hybrid_ddpg", "train", "--timesteps", str(timesteps), "--seed", "0"]
    command += ["--output-dir", str(out), "--eval-episodes", "20", "--no-progress-bar"]
    start = time.perf_counter()
    subprocess.run(command, cwd=checkout, check=True, capture_output=True)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", required=True, metavar="REF", help="the git commit to compare with")
    parser.add_argument("--timesteps", type=int, default=5000, help="env steps per train")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each checkout")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        reference = Path(scratch) / "reference"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(reference), args.against],
                       check=True, capture_output=True)  # fmt: skip
        try:
            seconds: dict[str, list[float]] = {"this": [], "reference": []}
            for repeat in range(args.repeats):
                order = [("this", ROOT), ("reference", reference)]
                for name, checkout in order if repeat % 2 == 0 else order[::-1]:
                    out = Path(scratch) / f"{name}_{repeat}"
                    seconds[name].append(train_seconds(checkout, args.timesteps, out))
                print(
                    f"repeat {repeat}: this {seconds['this'][-1]:.1f} s, {args.against} {seconds['reference'][-1]:.1f} s"
                )
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(reference)], check=False)
    ratios = np.array(seconds["this"]) / np.array(seconds["reference"])
    figure, axis = plt.subplots(figsize=(5, 3))
    axis.plot(ratios, marker="o")
    axis.axhline(1.0, color="k", linewidth=1)
    axis.set(xlabel="repeat", ylabel=f"train seconds, this / {args.against}")
    path = save(
        f"train_speed_against_{args.against}",  # one record per reference, as buffer_throughput's
        {
            "command": " ".join(["python -m benchmarks.measure train_speed", *(argv or sys.argv[1:])]),
            "against": args.against,
            "timesteps": args.timesteps,
            "repeats": args.repeats,
            "seconds": seconds,
            "ratio_median": float(np.median(ratios)),
            "ratios": ratios.tolist(),
        },
        figure,
    )
    print(f"train {args.timesteps} steps: this commit / {args.against} = {np.median(ratios):.3f} (median of "
          f"{args.repeats}); wrote {path}")  # fmt: skip


def train_speed_section(answers: Summary) -> list[str]:
    """``make train``'s seconds at a commit against an earlier one: one row per stored comparison."""
    records = [json.loads(path.read_text()) for path in sorted(RESULTS.glob("train_speed_against_*.json"))]
    if not records:
        return []
    rows = []
    for data in records:
        edits = " with uncommitted edits" if data.get("dirty") else ""
        rows.append(
            f"| `{data['commit']}`{edits} against `{data['against']}` | `{data['command']}` | "
            f"{np.median(data['seconds']['this']):.1f} / {np.median(data['seconds']['reference']):.1f} | "
            f"{data['ratio_median']:.3f}x ({' / '.join(f'{r:.2f}' for r in data['ratios'])}) |"
        )
    said = "; ".join(f"`{d['commit']}` / `{d['against']}`: {d['ratio_median']:.3f}x" for d in records)
    answers.append(("Is `make train` slower than before a change?", said, "make train's wall time (train_speed)"))
    return [
        "## make train's wall time (train_speed)",
        "",
        "`python -m sb3_hybrid_ddpg train` (the shipped entry, seed 0, start-up and the final test included) at a"
        " commit and at an earlier one, alternating per repeat; the ratio is the median of the per-repeat ratios.",
        "",
        *table_head("| commits | command | median seconds, this / earlier | ratio (per repeat) |"),
        *rows,
        "",
    ]


if __name__ == "__main__":
    main()
