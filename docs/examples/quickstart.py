"""read_rs end to end: build a small read-sim dataset (push_button), train READ, plan, draw the plan
over the image with matplotlib, and evaluate in the simulator (docs/python.md).

Usage: python quickstart.py WORKDIR [--train N] [--test N] [--resolution PX]

Needs the read_rs package (docs/python.md) and matplotlib for the overlay.
"""

import argparse
import time
from pathlib import Path

import numpy as np

import read_rs
from read_rs import sim

TASK = "PB"  # push_button
TEST_SEED = 1_000_000_000  # cargo xtask datasets' first test seed: disjoint from training


def build_dataset(path, split, first_seed, count, resolution):
    """`count` expert demonstrations of TASK, as `cargo xtask datasets` writes them."""
    first = sim.Scene(TASK, first_seed, resolution)
    with read_rs.DatasetWriter(path, task=first.task_name, split=split, camera=first.camera,
                               depth_range=(sim.NEAR_DEPTH, sim.FAR_DEPTH),
                               horizon=sim.HORIZON, replace=True) as writer:
        seed = first_seed
        while len(writer) < count:
            scene = sim.Scene(TASK, seed, resolution)
            seed += 1
            try:
                demo = scene.demonstrate()
            except read_rs.Error:  # the expert failed on this seed (rare): skip it
                continue
            rgb, depth, _ = scene.render()
            writer.push(rgb, depth, demo["motion_world"], seed=scene.seed,
                        description=scene.describe())
    return read_rs.Dataset(path)


def draw(rgb, camera, plan, path):
    """The refined (dots) and retrieved (rings) motions over the image, coloured by time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def pixels(motion):  # u, v in [-1, 1] (pixel centres, align-corners) -> pixel indices
        return ((motion[:, 0] + 1) / 2 * (camera.width - 1),
                (motion[:, 1] + 1) / 2 * (camera.height - 1))

    fig, ax = plt.subplots(figsize=(4, 4), dpi=100)
    ax.imshow(rgb)
    time_colour = np.linspace(0, 1, len(plan.motion_camera))
    x, y = pixels(plan.retrieved_camera)
    ax.scatter(x, y, s=30, facecolors="none", edgecolors=plt.cm.viridis(time_colour),
               label="retrieved")
    x, y = pixels(plan.motion_camera)
    ax.scatter(x, y, s=8, c=time_colour, cmap="viridis", label="refined")
    ax.set_axis_off()
    ax.legend(loc="lower left", fontsize=7)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("work", type=Path)
    parser.add_argument("--train", type=int, default=100)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--resolution", type=int, default=32)
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)

    started = time.perf_counter()
    train = build_dataset(args.work / "train", "train", 0, args.train, args.resolution)
    test = build_dataset(args.work / "test", "test", TEST_SEED, args.test, args.resolution)
    print(f"datasets: {len(train)} train, {len(test)} test episodes "
          f"({time.perf_counter() - started:.0f} s)")

    started = time.perf_counter()
    # The quick recipe's learning rate and batch with half its steps: a few minutes.
    summary = read_rs.train("read", train.dir, args.work / "model", preset="small",
                            recipe="quick", vae_steps=300, steps=600, discard_checkpoint=True)
    print(f"trained: {summary['steps']} steps, final loss {summary['final_loss']:.4f} "
          f"({time.perf_counter() - started:.0f} s)")

    planner = read_rs.Planner.load(args.work / "model")
    episode = test[0]
    plan = planner.plan(episode["rgb"], episode["depth"])
    print(f"plan of test episode 0: retrieved demonstration {plan.retrieved_index}, "
          f"{plan.timing.total_ms:.1f} ms")
    try:
        draw(episode["rgb"], test.camera, plan, args.work / "overlay.png")
        print(f"overlay: {args.work / 'overlay.png'}")
    except ImportError:
        print("overlay: skipped (pip install matplotlib)")

    # Evaluate: re-create each test scene from its seed, plan, execute in read-sim.
    for steps, label in ((0, "retrieval alone"), (None, "READ")):
        outcomes = []
        for i in range(len(test)):
            e = test[i]
            scene = sim.Scene(TASK, e["seed"], args.resolution)
            plan = planner.plan(e["rgb"], e["depth"], steps=steps)
            outcomes.append(scene.execute(plan.motion_camera))
        wins = sum(o.success for o in outcomes)
        reasons = sorted({o.reason.split("(")[0] for o in outcomes if not o.success})
        print(f"{label}: {wins}/{len(outcomes)} succeeded; failures: {', '.join(reasons) or '-'}")


if __name__ == "__main__":
    main()
