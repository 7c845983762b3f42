"""Write a read-dataset directory from your own arrays, with numpy and safetensors only.

Usage: python write_dataset_numpy.py OUT_DIR

The format's reference: every CRC, manifest field and camera convention by hand. With the
read_rs package installed, write_dataset.py beside this file does the same through
read_rs.DatasetWriter, with the Rust writer's checks.

`write_dataset` is the part to reuse: give it your images, depths, world-frame gripper
poses and camera, and it writes the shards and the manifest (docs/dataset-format.md).
`main` feeds it made-up arrays of the right shapes. Check the result with
`read-cli dataset validate OUT_DIR`.
"""

import json
import os
import sys
import zlib
from pathlib import Path

import numpy as np


def rot6d(rotation):
    """[..., 3, 3] rotation matrices -> [..., 6]: the first two rows, flattened."""
    return rotation[..., :2, :].reshape(*rotation.shape[:-2], 6)


def camera_frame_motion(position, rotation, grip, intrinsics, world_from_camera):
    """World poses -> the camera-frame motion [N, S, 10]: u, v, z, r6, grip.

    u, v are pixel-index coordinates normalised with align-corners to [-1, 1]; z is the
    camera-frame depth (OpenCV frame: x right, y down, z forward)."""
    camera_from_world = np.linalg.inv(world_from_camera)
    r_cw, t_cw = camera_from_world[:3, :3], camera_from_world[:3, 3]
    p = position @ r_cw.T + t_cw
    k = intrinsics
    u = (k["fx"] * p[..., 0] / p[..., 2] + k["cx"]) / (k["width"] - 1) * 2 - 1
    v = (k["fy"] * p[..., 1] / p[..., 2] + k["cy"]) / (k["height"] - 1) * 2 - 1
    r6 = rot6d(r_cw @ rotation)
    return np.concatenate([u[..., None], v[..., None], p[..., 2:], r6, grip[..., None]], -1)


def write_dataset(out_dir, rgb, depth, position, rotation, grip, intrinsics,
                  world_from_camera, near, far, task, split, seeds, descriptions,
                  shard_episodes=128):
    """rgb [N,H,W,3] uint8; depth [N,H,W] metres; position [N,S,3], rotation [N,S,3,3]
    and grip [N,S] (1 open, 0 closed) of the gripper in the world frame; intrinsics a
    dict fx, fy, cx, cy, width, height (pixels); world_from_camera a 4x4 matrix."""
    from safetensors.numpy import save_file

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=False)
    n, height, width, _ = rgb.shape
    motion = camera_frame_motion(position, rotation, grip, intrinsics, world_from_camera)
    motion_world = np.concatenate([position, rot6d(rotation), grip[..., None]], -1)
    shards = []
    for first in range(0, n, shard_episodes):
        part = slice(first, min(first + shard_episodes, n))
        name = f"shard-{len(shards):05d}.safetensors"
        save_file({
            "rgb": np.ascontiguousarray(rgb[part], dtype=np.uint8),
            "depth": np.ascontiguousarray(depth[part], dtype=np.float32),
            "motion": np.ascontiguousarray(motion[part], dtype=np.float32),
            "motion_world": np.ascontiguousarray(motion_world[part], dtype=np.float32),
        }, out / (name + ".tmp"))
        os.replace(out / (name + ".tmp"), out / name)  # complete files only
        data = (out / name).read_bytes()
        shards.append({"file": name, "first_episode": first,
                       "episodes": part.stop - first, "bytes": len(data),
                       "crc32": zlib.crc32(data)})
    manifest = {
        "format": "read-dataset", "version": 1, "task": task, "split": split,
        "count": n, "image": {"height": height, "width": width},
        "camera": {"intrinsics": intrinsics,
                   "world_from_camera": np.asarray(world_from_camera).tolist()},
        "depth": {"near": near, "far": far},
        "horizon": motion.shape[1], "shards": shards,
        "episodes": [{"index": i, "seed": int(s), "description": d}
                     for i, (s, d) in enumerate(zip(seeds, descriptions))],
    }
    # The manifest last: a directory without one is an unfinished dataset.
    (out / "manifest.json.tmp").write_text(json.dumps(manifest, indent=1))
    os.replace(out / "manifest.json.tmp", out / "manifest.json")


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """world_from_camera of a camera at `eye` looking at `target` (x right, y down)."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    m = np.eye(4)
    m[:3, :3] = np.stack([right, down, forward], axis=1)
    m[:3, 3] = eye
    return m


def made_up_data():
    """Six straight reaches from above the table to a goal, with random images: the
    arrays `write_dataset` takes (write_dataset.py uses them too)."""
    rng = np.random.default_rng(0)
    n, height, width, horizon = 6, 48, 64, 101
    focal = height / 2 / np.tan(np.radians(45.0) / 2)
    intrinsics = {"fx": focal, "fy": focal, "cx": (width - 1) / 2,
                  "cy": (height - 1) / 2, "width": width, "height": height}
    world_from_camera = look_at((1.3, 0.0, 0.8), (0.45, 0.0, 0.1))
    # Your data goes here. Made up: straight reaches from above the table to a goal.
    rgb = rng.integers(0, 256, size=(n, height, width, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 2.0, size=(n, height, width)).astype(np.float32)
    t = np.linspace(0.0, 1.0, horizon)[None, :, None]
    start = np.array([0.3, 0.0, 0.4])
    goal = np.column_stack([rng.uniform(0.35, 0.6, n), rng.uniform(-0.2, 0.2, n),
                            np.full(n, 0.05)])[:, None, :]
    position = start + t * (goal - start)
    yaw = rng.uniform(-np.pi, np.pi, n)
    c, s = np.cos(yaw), np.sin(yaw)
    pointing_down = np.diag([1.0, -1.0, -1.0])
    yaw_rotation = np.zeros((n, 3, 3))
    yaw_rotation[:, 0, 0], yaw_rotation[:, 0, 1] = c, -s
    yaw_rotation[:, 1, 0], yaw_rotation[:, 1, 1] = s, c
    yaw_rotation[:, 2, 2] = 1.0
    rotation = np.broadcast_to((yaw_rotation @ pointing_down)[:, None], (n, horizon, 3, 3))
    grip = np.where(t[..., 0] < 0.8, 1.0, 0.0) * np.ones((n, 1))
    seeds = range(100, 100 + n)
    descriptions = [f"reach to ({g[0, 0]:.2f}, {g[0, 1]:.2f})" for g in goal]
    return dict(rgb=rgb, depth=depth, position=position, rotation=rotation, grip=grip,
                intrinsics=intrinsics, world_from_camera=world_from_camera,
                seeds=seeds, descriptions=descriptions)


def main(out_dir):
    write_dataset(out_dir, **made_up_data(), near=0.1, far=3.0, task="my_reach",
                  split="train", shard_episodes=4)


if __name__ == "__main__":
    main(sys.argv[1])
