"""read_rs.Dataset (zero-copy, read-only views), DatasetWriter (the Rust writer's checks)
and validation, on datasets written from Python."""

import json
import subprocess

import numpy as np
import pytest

import read_rs
from read_rs import sim

from conftest import RESOLUTION, write_sim_dataset


def test_len_indexing_and_the_manifest(sim_dataset):
    dataset = read_rs.Dataset(sim_dataset)
    assert len(dataset) == 6
    assert dataset.task == "reach_target" and dataset.split == "train"
    assert dataset.image_size == (RESOLUTION, RESOLUTION) and dataset.horizon == 101
    assert dataset.depth_range == pytest.approx((sim.NEAR_DEPTH, sim.FAR_DEPTH))
    manifest = dataset.manifest
    on_disk = json.loads((sim_dataset / "manifest.json").read_text())
    # The camera is kept as a quaternion in memory: its matrix equal to rounding.
    camera, camera_on_disk = manifest.pop("camera"), on_disk.pop("camera")
    assert manifest == on_disk
    assert camera["intrinsics"] == camera_on_disk["intrinsics"]
    np.testing.assert_allclose(
        camera["world_from_camera"], camera_on_disk["world_from_camera"], atol=1e-12
    )
    episode = dataset[2]
    assert episode["index"] == 2 and episode["seed"] == manifest["episodes"][2]["seed"]
    assert episode["description"].startswith("reach_target seed")
    assert episode["rgb"].dtype == np.uint8 and episode["rgb"].shape == (16, 16, 3)
    assert episode["depth"].dtype == np.float32 and episode["depth"].shape == (16, 16)
    assert episode["motion"].shape == episode["motion_world"].shape == (101, 10)
    np.testing.assert_array_equal(dataset[-1]["rgb"], dataset[5]["rgb"])
    assert [e["index"] for e in dataset] == list(range(6))
    with pytest.raises(IndexError, match="6 episodes"):
        dataset[6]


def test_episodes_are_the_scenes_that_were_written(sim_dataset):
    episode = read_rs.Dataset(sim_dataset)[0]
    scene = sim.Scene("RT", episode["seed"], RESOLUTION)
    rgb, depth, _ = scene.render()
    np.testing.assert_array_equal(episode["rgb"], rgb)
    np.testing.assert_array_equal(episode["depth"], depth)
    # The writer re-derives each rotation from its 6D form: equal to float32 rounding.
    np.testing.assert_allclose(
        episode["motion_world"], scene.demonstrate()["motion_world"], atol=1e-6
    )


def test_arrays_are_read_only_views_of_the_mapped_shards(sim_dataset):
    dataset = read_rs.Dataset(sim_dataset)
    first, again = dataset[1], dataset[1]
    for key in ("rgb", "depth", "motion", "motion_world"):
        array = first[key]
        assert not array.flags.writeable and not array.flags.owndata, key
        # Two reads of one episode share memory: no copy was made.
        assert np.shares_memory(array, again[key]), key
        with pytest.raises(ValueError):
            array.flat[0] = 0
        with pytest.raises(ValueError):
            array.setflags(write=True)
    # The views keep the dataset alive after the object is gone.
    rgb = first["rgb"]
    expected = rgb.copy()
    del dataset, first, again
    np.testing.assert_array_equal(rgb, expected)


def test_network_image_is_the_datasets_normalisation(sim_dataset):
    dataset = read_rs.Dataset(sim_dataset)
    image = dataset.network_image(0)
    assert image.shape == (16, 16, 4) and image.dtype == np.float32
    np.testing.assert_allclose(image[..., :3], dataset[0]["rgb"] / 255.0, atol=1e-6)
    near, far = dataset.depth_range
    expected = np.clip((dataset[0]["depth"] - near) / (far - near), 0, 1)
    np.testing.assert_allclose(image[..., 3], expected, atol=1e-6)


def test_a_valid_dataset_has_no_problems_and_read_cli_agrees(sim_dataset, read_cli):
    assert read_rs.Dataset(sim_dataset).validate() == []
    assert read_rs.validate_dataset(sim_dataset) == []
    done = subprocess.run([read_cli, "dataset", "validate", str(sim_dataset)], capture_output=True)
    assert done.returncode == 0, done.stderr.decode()


def test_a_corrupt_shard_is_found(tmp_path):
    path = write_sim_dataset(tmp_path / "d", count=2)
    shard = next(path.glob("*.safetensors"))
    data = bytearray(shard.read_bytes())
    data[-5] ^= 0xFF
    shard.write_bytes(bytes(data))
    # Opening checks every shard's CRC-32: the reader refuses it, validation names it.
    with pytest.raises(read_rs.InvalidInputError, match="CRC-32"):
        read_rs.Dataset(path)
    problems = read_rs.validate_dataset(path)
    assert any("CRC-32" in p and shard.name in p for p in problems), problems


def test_validate_finds_bad_values_in_an_intact_dataset(tmp_path):
    # A depth of -1 written past the writer's checks (and the CRC recomputed) is found by
    # the full check, not by opening.
    path = write_sim_dataset(tmp_path / "d", count=2)
    manifest_path = path / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    shard = path / manifest["shards"][0]["file"]
    data = bytearray(shard.read_bytes())
    header_len = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + header_len])
    start = 8 + header_len + header["depth"]["data_offsets"][0]
    data[start : start + 4] = np.float32(-1.0).tobytes()
    shard.write_bytes(bytes(data))
    import zlib

    manifest["shards"][0]["crc32"] = zlib.crc32(bytes(data))
    manifest_path.write_text(json.dumps(manifest))
    problems = read_rs.Dataset(path).validate()
    assert any("depth" in p and "negative" in p.lower() for p in problems), problems


def test_opening_errors_are_oserrors_or_valueerrors(tmp_path):
    with pytest.raises(read_rs.FileError) as missing:
        read_rs.Dataset(tmp_path / "absent")
    assert isinstance(missing.value, OSError) and "absent" in str(missing.value)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "manifest.json").write_text("{ not json")
    with pytest.raises(read_rs.InvalidInputError, match="manifest"):
        read_rs.Dataset(tmp_path / "bad")
    assert read_rs.validate_dataset(tmp_path / "bad") != []


def writer(path, **overrides):
    camera = sim.Scene("RT", 0, RESOLUTION).camera
    options = dict(task="mine", split="train", camera=camera, depth_range=(0.3, 3.0), horizon=101)
    options.update(overrides)
    return read_rs.DatasetWriter(path, **options)


def test_the_writer_runs_the_rust_checks(tmp_path):
    scene = sim.Scene("RT", 0, RESOLUTION)
    rgb, depth, _ = scene.render()
    motion = scene.demonstrate()["motion_world"]
    w = writer(tmp_path / "w")
    bad_depth = depth.copy()
    bad_depth[3, 4] = np.nan
    with pytest.raises(read_rs.InvalidInputError, match="depth"):
        w.push(rgb, bad_depth, motion, seed=0)
    with pytest.raises(read_rs.InvalidInputError, match=r"uint8 \[H, W, 3\]"):
        w.push(rgb[..., :2], depth, motion, seed=0)
    with pytest.raises(read_rs.InvalidInputError, match="float32"):
        w.push(rgb, depth.astype(np.float64), motion, seed=0)
    behind = motion.copy()
    behind[:, 0] = 5.0  # x = 5 m: behind the camera at x = 1.5 looking towards -x
    with pytest.raises(read_rs.InvalidInputError, match="camera"):
        w.push(rgb, depth, behind, seed=0)
    with pytest.raises(read_rs.InvalidInputError, match="poses|horizon|101"):
        w.push(rgb, depth, motion[:50], seed=0)
    assert w.push(rgb, depth, motion, seed=7, description="one") == 0
    assert len(w) == 1
    manifest = w.finish()
    assert manifest["count"] == 1 and manifest["episodes"][0]["description"] == "one"
    with pytest.raises(read_rs.InvalidInputError, match="already finished"):
        w.finish()
    with pytest.raises(read_rs.FileError):
        writer(tmp_path / "w")
    with pytest.raises(read_rs.InvalidInputError, match="split"):
        writer(tmp_path / "x", split="training")
    with pytest.raises(read_rs.InvalidInputError):
        writer(tmp_path / "y", depth_range=(3.0, 0.3))


def test_an_exception_in_the_with_block_leaves_no_dataset(tmp_path):
    scene = sim.Scene("RT", 0, RESOLUTION)
    rgb, depth, _ = scene.render()
    motion = scene.demonstrate()["motion_world"]
    with pytest.raises(RuntimeError):
        with writer(tmp_path / "w") as w:
            w.push(rgb, depth, motion, seed=0)
            raise RuntimeError("stop")
    assert not (tmp_path / "w" / "manifest.json").exists()
    with pytest.raises(read_rs.Error):
        read_rs.Dataset(tmp_path / "w")


def test_replace_swaps_a_previous_dataset(tmp_path):
    path = write_sim_dataset(tmp_path / "d", count=2)
    write_sim_dataset_again = writer(path, replace=True)
    scene = sim.Scene("RT", 0, RESOLUTION)
    rgb, depth, _ = scene.render()
    write_sim_dataset_again.push(rgb, depth, scene.demonstrate()["motion_world"], seed=0)
    assert len(read_rs.Dataset(path)) == 2, "the old dataset stays until finish"
    write_sim_dataset_again.finish()
    assert len(read_rs.Dataset(path)) == 1
