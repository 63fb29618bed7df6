"""What pinning the numerical kernels (pepperlift.core.numerics) costs, and whether it changes the numbers, on this CPU.

Run: `.venv/bin/python benchmarks/numerics_bench.py [--rounds N]`; writes metrics/benchmark_numerics.json.

Two workloads, each in a fresh process per configuration (the libraries read the switches once, at load), with
every input generated from fixed seeds, so the same workload is the same computation on every machine:

- ``tensorflow``: the reward classifier (pepperlift.reward.classifier's tutorial CNN, 160x120) trained 2 epochs on
  96 seeded random images, as stage train_classifier trains it;
- ``torch``: 300 Adam updates of an actor and a critic of SB3's TD3 sizes (400-300 ReLU MLPs, batch 256,
  the ``rewards15`` state) on seeded random batches.

Configurations: ``pinned`` (what every stage runs with) and ``library_defaults`` (none of the switches set:
each library's own choice for this CPU), alternated ``--rounds`` times since the host's speed drifts. Each
row records the median seconds and the sha256 of the trained weights. On an AVX2-only CPU the two
configurations should give the same weights for torch; on an AVX-512 CPU the defaults take other kernels.
The figure that tells whether the pins make training CPU-independent is ``pinned``'s hash compared across
machines: `--compare FILE` (a benchmark_numerics.json from another CPU) prints which hashes agree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "metrics" / "benchmark_numerics.json"
WORKLOADS = ("tensorflow", "torch")
CONFIGS = ("pinned", "library_defaults")


def _digest(arrays) -> str:
    digest = hashlib.sha256()
    for array in arrays:
        digest.update(array.tobytes())
    return digest.hexdigest()


def tensorflow_workload() -> str:
    import numpy as np

    from pepperlift.reward.classifier import train
    from pepperlift.core.dataset import Split

    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (96, 120, 160, 3), dtype=np.uint8).astype(np.float32)
    labels = (images[:, 40:80, 60:100, 0].mean(axis=(1, 2)) > 127.5).astype(np.int64)
    data = Split(images, labels, [f"{i}.png" for i in range(len(labels))])
    model, _, _ = train(data, data, (160, 120), 2, 16, 1e-3, seed=0)
    return _digest(model.get_weights())


def torch_workload() -> str:
    import torch

    torch.manual_seed(0)
    torch.set_num_threads(1)
    actor = torch.nn.Sequential(torch.nn.Linear(15, 400), torch.nn.ReLU(), torch.nn.Linear(400, 300),
                                torch.nn.ReLU(), torch.nn.Linear(300, 4), torch.nn.Tanh())
    critic = torch.nn.Sequential(torch.nn.Linear(19, 400), torch.nn.ReLU(), torch.nn.Linear(400, 300),
                                 torch.nn.ReLU(), torch.nn.Linear(300, 1))
    optimisers = [torch.optim.Adam(net.parameters(), lr=1e-3) for net in (actor, critic)]
    generator = torch.Generator().manual_seed(1)
    for _ in range(300):
        states = torch.rand(256, 15, generator=generator)
        targets = torch.rand(256, 1, generator=generator)
        critic_loss = ((critic(torch.cat([states, actor(states).detach()], 1)) - targets) ** 2).mean()
        optimisers[1].zero_grad()
        critic_loss.backward()
        optimisers[1].step()
        actor_loss = -critic(torch.cat([states, actor(states)], 1)).mean()
        optimisers[0].zero_grad()
        actor_loss.backward()
        optimisers[0].step()
    return _digest([p.detach().numpy() for net in (actor, critic) for p in net.parameters()])


def worker(workload: str) -> None:
    start = time.perf_counter()
    digest = {"tensorflow": tensorflow_workload, "torch": torch_workload}[workload]()
    print(json.dumps({"seconds": time.perf_counter() - start, "sha256": digest}))


def run(workload: str, config: str) -> dict:
    from pepperlift.core.numerics import PINNED

    env = {key: value for key, value in os.environ.items() if key not in PINNED}
    env.update(PINNED if config == "pinned" else {}, TF_CPP_MIN_LOG_LEVEL="3", OMP_NUM_THREADS="1",
               TF_NUM_INTRAOP_THREADS="1", TF_NUM_INTEROP_THREADS="1", MKL_NUM_THREADS="1")
    result = subprocess.run([sys.executable, __file__, "--worker", workload], env=env, capture_output=True,
                            text=True, check=True, stdin=subprocess.DEVNULL)
    return json.loads(result.stdout.strip().splitlines()[-1])


def compare(mine: dict, other: dict) -> None:
    for workload in WORKLOADS:
        for config in CONFIGS:
            a, b = mine["results"][workload][config]["sha256"], other["results"][workload][config]["sha256"]
            print(f"{workload:10s} {config:16s} {'same' if a == b else 'DIFFERENT'} "
                  f"({mine['host']['kernel_flags']} vs {other['host']['kernel_flags']})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--worker", choices=WORKLOADS, help=argparse.SUPPRESS)
    parser.add_argument("--compare", type=Path, help="a benchmark_numerics.json written on another CPU")
    args = parser.parse_args()
    if args.worker:
        return worker(args.worker)
    from pepperlift.core.host import cpu
    from pepperlift.core.io import write_json

    runs = {(w, c): [] for w in WORKLOADS for c in CONFIGS}
    for _ in range(args.rounds):
        for workload in WORKLOADS:
            for config in CONFIGS:
                runs[workload, config].append(run(workload, config))
    results = {}
    for (workload, config), rows in runs.items():
        digests = {row["sha256"] for row in rows}
        assert len(digests) == 1, f"{workload} {config}: not deterministic on this machine ({digests})"
        results.setdefault(workload, {})[config] = {
            "median_s": round(statistics.median(row["seconds"] for row in rows), 3), "sha256": digests.pop()}
    for workload, row in results.items():
        row["pinned_over_defaults"] = round(row["pinned"]["median_s"] / row["library_defaults"]["median_s"], 3)
        row["same_weights"] = row["pinned"]["sha256"] == row["library_defaults"]["sha256"]
        print(f"{workload:10s} pinned {row['pinned']['median_s']:.2f} s, defaults "
              f"{row['library_defaults']['median_s']:.2f} s (x{row['pinned_over_defaults']}), "
              f"same weights: {row['same_weights']}")
    report = {"rounds": args.rounds, "results": results, "host": cpu()}
    write_json(OUT, report)
    if args.compare:
        compare(report, json.loads(args.compare.read_text()))


if __name__ == "__main__":
    main()
