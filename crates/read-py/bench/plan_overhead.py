"""Python's overhead per plan against the Rust call it wraps (docs/performance.md).

Usage: python plan_overhead.py [MODEL_DIR] [REPEATS]   (default: the embedded model)

For each of REPEATS plans of read-sim reach_target scenes at the model's resolution, the
wall-clock time of `planner.plan(rgb, depth)` in Python is set against the time Rust
measured for the same call's plan (`plan.timing.total_ms`: encoding, retrieval, the N
refinement calls). The difference is everything the binding adds: argument checks, the
copy and normalisation of the image, the finiteness check, both frames of both motions
and the numpy arrays. Medians are reported.
"""

import sys
import time

import numpy as np

import read_rs
from read_rs import sim


def main(model=None, repeats=41):
    planner = read_rs.Planner.load(model) if model else read_rs.Planner.default()
    height, _ = planner.image_size
    scenes = [sim.Scene("RT", 5000 + i, height).render() for i in range(repeats)]
    planner.plan(scenes[0][0], scenes[0][1])  # warm-up
    wall, rust = [], []
    for rgb, depth, _ in scenes:
        started = time.perf_counter()
        plan = planner.plan(rgb, depth)
        wall.append((time.perf_counter() - started) * 1e3)
        rust.append(plan.timing.total_ms)
    wall, rust = np.array(wall), np.array(rust)
    overhead = wall - rust
    print(f"{planner!r}, {repeats} plans")
    print(f"python wall per plan: median {np.median(wall):.3f} ms")
    print(f"rust plan (timing.total_ms): median {np.median(rust):.3f} ms")
    print(f"overhead: median {np.median(overhead):.3f} ms = "
          f"{100 * np.median(overhead / rust):.2f} % of the plan time")


if __name__ == "__main__":
    main(*(sys.argv[1:2] or [None]), *(int(a) for a in sys.argv[2:3]))
