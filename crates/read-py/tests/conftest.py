"""Fixtures shared by the read_rs tests: small read-sim datasets written through
read_rs.DatasetWriter, a tiny model trained through read_rs.train, and the read-cli binary
for the agreement tests.

Everything is made once per session at 16 x 16 pixels (the tiny encoder's smallest) so the
suite runs in well under two minutes on two cores.
"""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import read_rs
from read_rs import sim

RESOLUTION = 16
REPO = Path(__file__).resolve().parents[3]


def write_sim_dataset(path, *, task="RT", split="train", first_seed=0, count=6):
    """`count` episodes of read-sim's expert, seeds from `first_seed` (failures skipped),
    written as `cargo xtask datasets` writes them."""
    camera = sim.Scene(task, first_seed, RESOLUTION).camera
    with read_rs.DatasetWriter(
        path,
        task=sim.Scene(task, first_seed, RESOLUTION).task_name,
        split=split,
        camera=camera,
        depth_range=(sim.NEAR_DEPTH, sim.FAR_DEPTH),
        horizon=sim.HORIZON,
    ) as writer:
        seed = first_seed
        while len(writer) < count:
            assert seed < first_seed + 4 * count, "the expert fails too often"
            scene = sim.Scene(task, seed, RESOLUTION)
            try:
                demo = scene.demonstrate()
            except read_rs.Error:
                seed += 1
                continue
            rgb, depth, _ = scene.render()
            writer.push(rgb, depth, demo["motion_world"], seed=seed, description=scene.describe())
            seed += 1
    return Path(path)


@pytest.fixture(scope="session")
def sim_dataset(tmp_path_factory):
    """Six reach_target training episodes."""
    return write_sim_dataset(tmp_path_factory.mktemp("data") / "RT-train")


@pytest.fixture(scope="session")
def test_dataset(tmp_path_factory):
    """Three reach_target test episodes with seeds the training set does not have."""
    return write_sim_dataset(
        tmp_path_factory.mktemp("data") / "RT-test", split="test", first_seed=1000, count=3
    )


TINY = dict(preset="tiny", steps=4, vae_steps=4, batch_size=2, progress=False)


@pytest.fixture(scope="session")
def tiny_model(sim_dataset, tmp_path_factory):
    """A tiny READ model trained for a few steps."""
    out = tmp_path_factory.mktemp("models") / "read-tiny"
    read_rs.train("read", sim_dataset, out, **TINY)
    return out


@pytest.fixture(scope="session")
def read_cli():
    """The read-cli binary: $READ_CLI (CI sets it, and then it must exist), else the
    newest build under the cargo target directory."""
    given = os.environ.get("READ_CLI")
    if given:
        assert Path(given).is_file(), f"READ_CLI={given} does not exist"
        return given
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    found = [p for p in (target / "release" / "read-cli", target / "debug" / "read-cli") if p.is_file()]
    if not found:
        on_path = shutil.which("read-cli")
        if on_path:
            return on_path
        pytest.skip("no read-cli binary: build it (cargo build -p read-cli) or set READ_CLI")
    return str(max(found, key=lambda p: p.stat().st_mtime))
