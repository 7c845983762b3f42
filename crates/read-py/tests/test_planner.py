"""read_rs.Planner: the default and a tiny trained model, both frames, batching, task
switching, the GIL, and agreement with `read-cli infer`."""

import json
import subprocess
import threading
import time

import numpy as np
import pytest

import read_rs
from read_rs import sim

from conftest import RESOLUTION, write_sim_dataset


@pytest.fixture(scope="module")
def default_planner():
    return read_rs.Planner.default()


@pytest.fixture(scope="module")
def scene64():
    return sim.Scene("RT", 4242, 64)


def test_the_default_model_is_the_embedded_read_model(default_planner):
    p = default_planner
    assert p.method == "read" and p.inference_steps == 10
    assert p.image_size == (64, 64) and p.horizon == 101
    assert p.task == "reach_target" and p.database_len == 100
    assert p.depth_range == pytest.approx((0.3, 3.0))
    assert p.camera == sim.Scene("RT", 0, 64).camera


def test_a_plan_has_both_frames_the_retrieval_and_the_timing(default_planner, scene64):
    rgb, depth, camera = scene64.render()
    plan = default_planner.plan(rgb, depth)
    for name in ("motion_camera", "motion_world", "retrieved_camera", "retrieved_world"):
        array = getattr(plan, name)
        assert array.shape == (101, 10) and array.dtype == np.float32, name
    np.testing.assert_allclose(camera.to_world_motion(plan.motion_camera), plan.motion_world, atol=1e-5)
    np.testing.assert_allclose(
        camera.to_world_motion(plan.retrieved_camera), plan.retrieved_world, atol=1e-5
    )
    assert 0 <= plan.retrieved_index < 100 and plan.retrieved_score >= 0
    t = plan.timing
    assert t.total_ms == pytest.approx(t.encode_ms + t.retrieval_ms + t.refinement_ms)
    assert t.refinement_ms > 0
    # Refinement moved the motion away from the retrieved one; grip stays in [0, 1].
    assert not np.array_equal(plan.motion_camera, plan.retrieved_camera)
    assert plan.motion_camera[:, 9].min() >= 0 and plan.motion_camera[:, 9].max() <= 1


def test_plans_are_deterministic_and_steps_zero_is_retrieval(default_planner, scene64):
    rgb, depth, _ = scene64.render()
    a = default_planner.plan(rgb, depth)
    b = default_planner.plan(rgb, depth)
    np.testing.assert_array_equal(a.motion_camera, b.motion_camera)
    retrieval = default_planner.plan(rgb, depth, steps=0)
    np.testing.assert_array_equal(retrieval.motion_camera, a.retrieved_camera)
    assert retrieval.retrieved_index == a.retrieved_index
    one = default_planner.plan(rgb, depth, steps=1)
    assert not np.array_equal(one.motion_camera, a.motion_camera)
    # The per-call N does not stick.
    assert default_planner.inference_steps == 10
    np.testing.assert_array_equal(default_planner.plan(rgb, depth).motion_camera, a.motion_camera)


def test_plan_batch_takes_stacks_or_lists_and_matches_single_plans(default_planner):
    scenes = [sim.Scene("RT", s, 64).render() for s in (7, 8, 9)]
    rgbs = np.stack([s[0] for s in scenes])
    depths = np.stack([s[1] for s in scenes])
    stacked = default_planner.plan_batch(rgbs, depths)
    listed = default_planner.plan_batch([s[0] for s in scenes], [s[1] for s in scenes])
    assert len(stacked) == len(listed) == 3
    for i, (rgb, depth, _) in enumerate(scenes):
        single = default_planner.plan(rgb, depth)
        np.testing.assert_array_equal(stacked[i].motion_camera, listed[i].motion_camera)
        assert stacked[i].retrieved_index == single.retrieved_index
        np.testing.assert_allclose(stacked[i].motion_camera, single.motion_camera, atol=1e-4)
    with pytest.raises(read_rs.InvalidInputError, match="3 rgb images but 2 depth maps"):
        default_planner.plan_batch(rgbs, depths[:2])
    with pytest.raises(read_rs.InvalidInputError, match=r"depth\[1\]"):
        default_planner.plan_batch(rgbs, [depths[0], depths[1][:5], depths[2]])


def test_bad_observations_are_errors_naming_the_problem(default_planner, scene64):
    rgb, depth, _ = scene64.render()
    cases = [
        ((rgb.astype(np.float32), depth), r"rgb must be a uint8 \[H, W, 3\] array, not a float32"),
        ((rgb, depth.astype(np.float64)), "depth must be a float32"),
        ((rgb[:32], depth[:32]), "the model takes 64 x 64"),
        ((rgb, depth[:, :32]), "depth has shape"),
        ((rgb.tolist(), depth), "not a numpy array"),
    ]
    for args, message in cases:
        with pytest.raises(read_rs.InvalidInputError, match=message):
            default_planner.plan(*args)
    bad = depth.copy()
    bad[10, 20] = np.nan
    with pytest.raises(ValueError, match="row 10, column 20"):
        default_planner.plan(rgb, bad)
    with pytest.raises(read_rs.InvalidInputError, match="10000"):
        default_planner.plan(rgb, depth, steps=10**6)
    with pytest.raises(read_rs.InvalidInputError, match="depth_range"):
        default_planner.plan(rgb, depth, depth_range=(2.0, 1.0))


def test_loading_errors(tmp_path, sim_dataset):
    with pytest.raises(read_rs.FileError, match="does not exist"):
        read_rs.Planner.load(tmp_path / "absent")
    (tmp_path / "file").write_text("x")
    with pytest.raises(read_rs.InvalidInputError, match="is a file"):
        read_rs.Planner.load(tmp_path / "file")
    with pytest.raises(read_rs.Error, match="cannot load the model"):
        read_rs.Planner.load(sim_dataset)


def test_set_database_switches_the_retrieval_set(tiny_model, sim_dataset, test_dataset):
    planner = read_rs.Planner.load(tiny_model)
    assert planner.database_len == 6
    episode = read_rs.Dataset(test_dataset)[0]
    before = planner.plan(episode["rgb"], episode["depth"], steps=0)
    planner.set_database(test_dataset)
    assert planner.database_len == 3
    after = planner.plan(episode["rgb"], episode["depth"], steps=0)
    # Its own demonstration is now in the database, and retrieval alone returns it.
    assert after.retrieved_index == 0
    np.testing.assert_allclose(after.motion_camera, episode["motion"], atol=1e-6)
    assert not np.array_equal(before.motion_camera, after.motion_camera)


def test_set_database_refuses_another_image_size(default_planner, sim_dataset):
    with pytest.raises(read_rs.InvalidInputError, match="the model takes 64 x 64"):
        default_planner.set_database(sim_dataset)
    assert default_planner.database_len == 100


def test_planning_releases_the_gil(default_planner, scene64):
    rgb, depth, _ = scene64.render()
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    thread = threading.Thread(target=spin)
    thread.start()
    try:
        time.sleep(0.2)
        a, t0 = count[0], time.perf_counter()
        time.sleep(0.2)
        rate = (count[0] - a) / (time.perf_counter() - t0)
        before, t0 = count[0], time.perf_counter()
        default_planner.plan(rgb, depth, steps=50)
        during = (count[0] - before) / (time.perf_counter() - t0)
    finally:
        stop.set()
        thread.join()
    # Holding the GIL would leave the thread one switch interval (5 ms) of the call.
    assert during > 0.05 * rate, (during, rate)


def test_identical_to_read_cli_infer(tiny_model, test_dataset, read_cli):
    dataset = read_rs.Dataset(test_dataset)
    planner = read_rs.Planner.load(tiny_model)
    for episode in (0, 2):
        done = subprocess.run(
            [read_cli, "infer", "--model", str(tiny_model), "--dataset", str(test_dataset),
             "--episode", str(episode)],
            capture_output=True,
        )
        assert done.returncode == 0, done.stderr.decode()
        report = json.loads(done.stdout)
        e = dataset[episode]
        plan = planner.plan(e["rgb"], e["depth"])
        np.testing.assert_array_equal(
            plan.motion_camera, np.array(report["motion"]["camera"], dtype=np.float32)
        )
        np.testing.assert_array_equal(
            plan.motion_world, np.array(report["motion"]["world"], dtype=np.float32)
        )
        assert plan.retrieved_index == report["retrieved"]["index"]
        np.testing.assert_array_equal(
            plan.retrieved_camera, np.array(report["retrieved"]["camera"], dtype=np.float32)
        )


def test_read_cli_plan_writes_what_the_package_plans(tiny_model, test_dataset, read_cli, tmp_path):
    out = tmp_path / "plans.jsonl"
    done = subprocess.run(
        [read_cli, "plan", "--model", str(tiny_model), "--data", str(test_dataset),
         "--out", str(out), "--batch-size", "2", "-n", "3"],
        capture_output=True,
    )
    assert done.returncode == 0, done.stderr.decode()
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    dataset = read_rs.Dataset(test_dataset)
    assert [line["episode"] for line in lines] == list(range(len(dataset)))
    planner = read_rs.Planner.load(tiny_model)
    for line in lines:
        e = dataset[line["episode"]]
        assert line["seed"] == e["seed"]
        plan = planner.plan(e["rgb"], e["depth"], steps=3)
        assert line["retrieved"]["index"] == plan.retrieved_index
        np.testing.assert_allclose(
            np.array(line["motion"]["camera"], dtype=np.float32), plan.motion_camera, atol=1e-4
        )
    assert not list(tmp_path.glob(".*tmp*")), "no temporary left behind"


def test_seeds_and_samples_are_draws_of_the_noise(default_planner, scene64):
    rgb, depth, _ = scene64.render()
    plain = default_planner.plan(rgb, depth).motion_camera
    assert np.array_equal(default_planner.plan(rgb, depth, seed=0).motion_camera, plain), \
        "the model's seed is 0"
    seven = default_planner.plan(rgb, depth, seed=7).motion_camera
    assert not np.array_equal(seven, plain)
    draws = default_planner.plan_samples(rgb, depth, 3, seed=6)
    assert len(draws) == 3
    np.testing.assert_allclose(draws[1].motion_camera, seven, atol=1e-4)
    assert all(d.retrieved_index == draws[0].retrieved_index for d in draws)
    # A call's seed does not stay with the planner.
    assert np.array_equal(default_planner.plan(rgb, depth).motion_camera, plain)
    with pytest.raises(read_rs.InvalidInputError, match="samples"):
        default_planner.plan_samples(rgb, depth, 0)
