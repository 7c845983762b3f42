#!/usr/bin/env python3
"""Where a plan presses, against the expert: the lowest pose of each motion.

For the first EPISODES episodes of a dataset, plans each with `read-cli infer` (the
refined motion and the retrieved one), finds the lowest pose (world z) of the expert's,
the refined and the retrieved motion, and prints the horizontal distance and the height
difference of the refined and the retrieved lowest pose from the expert's, in
millimetres, with the mean size of the second difference of each motion's positions (how
jittery it is). On push_button the lowest pose is the press: a press a few millimetres
higher than the expert's stops short of the button's travel.

    python3 docs/examples/press_depth.py MODEL DATASET EPISODES [READ_CLI]

Needs numpy. READ_CLI defaults to target/release/read-cli.
"""

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

DTYPES = {"F32": np.float32, "U8": np.uint8, "U16": np.uint16, "U64": np.uint64}


def world_motions(dataset: Path) -> np.ndarray:
    """Every episode's `motion_world`, in episode order, read from the shards."""
    manifest = json.loads((dataset / "manifest.json").read_text())
    motions = []
    for shard in manifest["shards"]:
        data = (dataset / shard["file"]).read_bytes()
        (n,) = struct.unpack("<Q", data[:8])
        header = json.loads(data[8 : 8 + n])
        entry = header["motion_world"]
        start, end = entry["data_offsets"]
        raw = data[8 + n + start : 8 + n + end]
        motions.append(np.frombuffer(raw, dtype=DTYPES[entry["dtype"]]).reshape(entry["shape"]))
    return np.concatenate(motions)


def lowest(motion: np.ndarray) -> np.ndarray:
    return motion[np.argmin(motion[:, 2]), :3]


def jitter_mm(motion: np.ndarray) -> float:
    return 1000 * float(np.mean(np.linalg.norm(np.diff(motion[:, :3], 2, axis=0), axis=1)))


def main() -> None:
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    model, dataset, episodes = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
    cli = sys.argv[4] if len(sys.argv) > 4 else "target/release/read-cli"
    experts = world_motions(dataset)
    print("episode | refined: dxy dz (mm) jitter | retrieved: dxy dz (mm) jitter")
    rows = []
    for i in range(min(episodes, len(experts))):
        out = subprocess.run(
            [cli, "infer", "--model", model, "--dataset", str(dataset), "--episode", str(i),
             "--format", "json"],
            check=True, capture_output=True, text=True,
        ).stdout
        plan = json.loads(out)
        expert = lowest(experts[i])
        row = [i]
        for motion in (np.array(plan["motion"]["world"]), np.array(plan["retrieved"]["world"])):
            p = lowest(motion)
            row += [1000 * np.linalg.norm(p[:2] - expert[:2]), 1000 * (p[2] - expert[2]),
                    jitter_mm(motion)]
        rows.append(row)
        print("%7d | %5.1f %+6.1f %5.2f | %5.1f %+6.1f %5.2f" % tuple(row))
    a = np.array(rows)
    print("mean |dz|: refined %.1f mm, retrieved %.1f mm; sd of dz: refined %.1f, retrieved %.1f"
          % (np.abs(a[:, 2]).mean(), np.abs(a[:, 5]).mean(), a[:, 2].std(), a[:, 5].std()))


if __name__ == "__main__":
    main()
