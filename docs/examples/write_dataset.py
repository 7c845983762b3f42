"""Write a read-dataset directory from your own arrays with read_rs.DatasetWriter.

Usage: python write_dataset.py OUT_DIR

The Rust writer behind read_rs checks each episode as it is pushed (shapes, finite
non-negative depth, poses in front of the camera), computes the camera-frame motion from
the world-frame one, writes the shards under temporary names and the manifest last; an
exception inside the `with` block leaves no dataset. The arrays are the made-up ones of
write_dataset_numpy.py beside this file, the format's numpy-only reference, which writes
the same dataset by hand. Check the result with `read-cli dataset validate OUT_DIR` or
`read_rs.validate_dataset(OUT_DIR)`.

`write_dataset` (the numpy-only writer, which lived here before it moved to
write_dataset_numpy.py) can still be imported from this module, without read_rs.
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from write_dataset_numpy import made_up_data, write_dataset  # noqa: E402, F401


def main(out_dir):
    import read_rs

    data = made_up_data()
    k = data["intrinsics"]
    camera = read_rs.Camera(k["fx"], k["fy"], k["cx"], k["cy"], k["width"], k["height"],
                            data["world_from_camera"])
    # World-frame motions [N, S, 10]: position, 6D rotation (first two rows), grip.
    motion_world = np.concatenate(
        [data["position"], read_rs.rot6d_from_matrix(data["rotation"]), data["grip"][..., None]],
        axis=-1,
    ).astype(np.float32)
    with read_rs.DatasetWriter(out_dir, task="my_reach", split="train", camera=camera,
                               depth_range=(0.1, 3.0), horizon=motion_world.shape[1],
                               shard_episodes=4) as writer:
        for rgb, depth, motion, seed, description in zip(
            data["rgb"], data["depth"], motion_world, data["seeds"], data["descriptions"]
        ):
            writer.push(rgb, depth, motion, seed=seed, description=description)
    print(f"{out_dir}: {len(read_rs.Dataset(out_dir))} episodes, "
          f"problems: {read_rs.validate_dataset(out_dir) or 'none'}")


if __name__ == "__main__":
    main(sys.argv[1])
