"""One actor call on one CPU thread: the exported ONNX actor on onnxruntime against torch, p50 / p99 (issue #44).

    python -m benchmarks.measure actor_latency            # the shipped entry's [64, 64] actor and a [256, 256] one

Per network: SB3's ``model.predict(obs, deterministic=True)`` (what a Python controller calls), the torch actor's
forward alone under ``no_grad``, and onnxruntime's session on the exported graph (``OnnxPolicy``), each on one
observation as the env gives it. The three are timed interleaved, in blocks of ``CALLS`` calls, ``REPEATS`` times
over, so that a slower stretch of the machine falls on all of them; the page reports each one's p50 and p99 over all
calls and the median over repeats of their p99 ratio. Saves results/actor_latency.json and .png.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import save

CALLS = 2000
REPEATS = 5
NETWORKS = {"64x64": [64, 64], "256x256": [256, 256]}


def timings(call: Any, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        start = time.perf_counter_ns()
        call()
        out[i] = time.perf_counter_ns() - start
    return out / 1000.0  # microseconds


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=CALLS)
    parser.add_argument("--repeats", type=int, default=REPEATS)
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3 import DDPG

    import sb3_hybrid_ddpg  # noqa: F401  (registers the envs)
    from sb3_hybrid_ddpg.export import OnnxPolicy, export_onnx

    torch.set_num_threads(1)
    results: dict[str, Any] = {}
    for name, net_arch in NETWORKS.items():
        model = DDPG("MlpPolicy", "KukaReach-v0", policy_kwargs={"net_arch": net_arch}, buffer_size=10, seed=0)
        obs = model.observation_space.sample()
        with tempfile.TemporaryDirectory() as folder:
            onnx = OnnxPolicy(export_onnx(model, Path(folder) / "actor.onnx"), threads=1)
            tensor = torch.as_tensor(obs[None])

            def forward(tensor: torch.Tensor = tensor, model: Any = model) -> None:
                with torch.no_grad():
                    model.actor(tensor)

            calls = {
                "sb3_predict": lambda model=model, obs=obs: model.predict(obs, deterministic=True),
                "torch_forward": forward,
                "onnxruntime": lambda onnx=onnx, obs=obs: onnx.predict(obs),
            }
            for call in calls.values():  # warm-up
                timings(call, 200)
            samples: dict[str, list[np.ndarray]] = {k: [] for k in calls}
            for _ in range(args.repeats):
                for key, call in calls.items():
                    samples[key].append(timings(call, args.calls))
        every = {k: np.concatenate(v) for k, v in samples.items()}
        results[name] = {
            **{
                key: {"p50_us": float(np.percentile(v, 50)), "p99_us": float(np.percentile(v, 99))}
                for key, v in every.items()
            },
            "onnx_over_torch_p99": float(
                np.median(
                    [
                        np.percentile(o, 99) / np.percentile(t, 99)
                        for o, t in zip(samples["onnxruntime"], samples["torch_forward"], strict=True)
                    ]
                )
            ),
        }
        row = results[name]
        print(
            f"{name}: " + ", ".join(f"{k} p50 {row[k]['p50_us']:.0f} us, p99 {row[k]['p99_us']:.0f} us" for k in calls)
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3))
    keys = ["sb3_predict", "torch_forward", "onnxruntime"]
    for offset, name in enumerate(NETWORKS):
        axis.bar(np.arange(3) + 0.4 * offset, [results[name][k]["p99_us"] for k in keys], 0.4, label=name)
    axis.set_xticks(np.arange(3) + 0.2, keys)
    axis.set_ylabel("one call, p99 (µs, one thread)")
    axis.legend(frameon=False)
    path = save("actor_latency", {"calls": args.calls, "repeats": args.repeats, "results": results}, figure)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
