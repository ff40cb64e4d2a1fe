"""Wall time of the NN training-data generator (afr_bench.lab.nn_data, issue 13 item 8; goal <= 5 min for the
thesis's 200 000 s on this machine).

Usage: .venv/bin/python bench/nn_data_bench.py [--seconds 200000] [--engines 100] [--cycle-fraction 0.1]

Prints the simulated seconds kept, the wall time (data generation only; the protection tables of the random
chunks are built first and timed separately), the ratio to real time, stalls, and the batch/lane counts.
Figures only, no assertions (test/controllers/test_nn_data.py asserts).
"""
from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=200000.0, help="simulated seconds to generate")
    ap.add_argument("--engines", type=int, default=100, help="engines in the batch")
    ap.add_argument("--cycle-fraction", type=float, default=0.1, help="share of drive-cycle segments")
    ap.add_argument("--seed", type=int, default=4)
    a = ap.parse_args(argv)
    from afr_bench.lab import nn_data
    from afr_bench.lab.train import protection_map
    t0 = time.perf_counter()
    tmap = protection_map(False)
    t_map = time.perf_counter() - t0
    segs = nn_data.plan(a.seconds, a.seed, a.cycle_fraction)
    data = nn_data.generate(segs, n_engines=a.engines, tmap=tmap)
    n_cyc = sum(s.kind == "cycle" for s in segs)
    print(f"protection tables: {t_map:.1f} s wall")
    print(f"generated {data.simulated_s:.0f} s of {a.seconds:.0f} s planned ({len(segs)} segments: {n_cyc} drive-cycle "
          f"pieces, {len(segs) - n_cyc} random chunks; {int(data.stalled.sum())} stalled) with {data.n_engines} "
          f"engines in {data.wall_s:.1f} s wall = {data.simulated_s / data.wall_s:.0f}x real time "
          f"({data.info['batch_steps']} batch steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
