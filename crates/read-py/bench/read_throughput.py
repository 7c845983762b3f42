"""The Python side of the reading comparison in docs/performance.md: the same two passes
as `cargo run --release -p read-dataset --example read_throughput` with read_rs.Dataset.

Usage: python read_throughput.py DATASET_DIR [REPEATS]

`access` indexes each episode (a dict of read-only numpy views of the mapped shards, no
byte copied); `copy` copies the four arrays with np.array, as a batch loader does.
"""

import sys
import time

import numpy as np

import read_rs


def main(path, repeats=21):
    dataset = read_rs.Dataset(path)
    n = len(dataset)
    access, copy = [], []
    checksum = 0.0
    for _ in range(repeats):
        started = time.perf_counter()
        for i in range(n):
            checksum += dataset[i]["depth"].size
        access.append(time.perf_counter() - started)
        started = time.perf_counter()
        for i in range(n):
            e = dataset[i]
            rgb, depth = np.array(e["rgb"]), np.array(e["depth"])
            motion, world = np.array(e["motion"]), np.array(e["motion_world"])
            checksum += float(rgb[0, 0, 0]) + float(depth[0, 0]) + motion[0, 0] + world[0, 0]
        copy.append(time.perf_counter() - started)
    a, c = float(np.median(access)), float(np.median(copy))
    e = dataset[0]
    size = sum(e[k].nbytes for k in ("rgb", "depth", "motion", "motion_world"))
    print(f"{n} episodes of {size} bytes, {repeats} repeats (checksum {checksum:.0f})")
    print(f"access: {a / n * 1e6:.3f} us/episode ({n / a:.0f} episodes/s)")
    print(f"copy:   {c / n * 1e6:.3f} us/episode ({n / c:.0f} episodes/s, {size * n / c / 1e9:.2f} GB/s)")


if __name__ == "__main__":
    main(sys.argv[1], *(int(a) for a in sys.argv[2:3]))
