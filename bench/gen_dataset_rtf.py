"""Benchmark gen-dataset speed: real-time factor per worker and scaling from 1 to N workers.

    python bench/gen_dataset_rtf.py [--backend drake|mujoco] [--trajectories 4] [--duration 6]
                                    [--workers 1 2] [--warmup 1.0]

For each worker count it simulates the same trajectories (indices 0..n-1, seed 0) and prints:
- per-worker RTF: simulated s / wall s of the worker that ran each trajectory (mean over trajectories);
- CPU RTF: simulated s / process CPU s (independent of how busy the machine is);
- throughput: simulated s of all trajectories / wall s of the whole run (what two workers should double);
- the 1-minute load average before and after (the machine may be shared).
Nothing is written. Run it on an idle machine for scaling numbers (it uses the real controller stack).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="drake", choices=["drake", "mujoco"])
    ap.add_argument("--trajectories", type=int, default=4)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--warmup", type=float, default=1.0)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()

    from stages.dataset.defaults import default_config
    from stages.dataset.generate import simulate

    cfg = default_config()
    cfg.update(backend=args.backend, duration=args.duration, warmup=args.warmup)
    print(f"backend {args.backend}, {args.trajectories} trajectories of {args.duration:g} s (+{args.warmup:g} s "
          f"warm-up), {os.cpu_count()} CPUs")
    base = None
    for w in args.workers:
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        results = list(simulate(cfg, range(args.trajectories), workers=w))
        wall = time.perf_counter() - t0
        sim = sum(r.sim_time for r in results)
        rtf = sum(r.sim_time / r.wall_time for r in results) / len(results)
        cpu_rtf = sim / sum(r.cpu_time for r in results)
        throughput = sim / wall
        base = base or throughput
        falls = sum(r.fell for r in results)
        print(f"workers {w}: per-worker RTF {rtf:.2f}, CPU RTF {cpu_rtf:.2f}, throughput {throughput:.2f} sim-s/s "
              f"({throughput / base:.2f}x workers=1's), wall {wall:.1f} s incl. worker start-up, falls {falls}, "
              f"load avg {load0:.1f} -> {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
