"""read_rs.sim: scenes, rendering, experts and execution."""

import numpy as np
import pytest

import read_rs
from read_rs import sim


def test_tasks_and_constants():
    tasks = dict(sim.tasks())
    assert len(tasks) == 12 and tasks["RT"] == "reach_target"
    assert sim.HORIZON == 101 and 0 < sim.NEAR_DEPTH < sim.FAR_DEPTH


def test_a_scene_is_its_seed():
    a, b, c = sim.Scene("RT", 3, 16), sim.Scene("reach_target", 3, 16), sim.Scene("rt", 4, 16)
    assert a.task == "RT" and a.task_name == "reach_target" and a.seed == 3
    assert a.describe() == b.describe() != c.describe()
    rgb, depth, camera = a.render()
    assert rgb.shape == (16, 16, 3) and rgb.dtype == np.uint8
    assert depth.shape == (16, 16) and depth.dtype == np.float32
    assert camera == a.camera
    assert np.isfinite(depth).all() and depth.max() <= sim.FAR_DEPTH
    np.testing.assert_array_equal(rgb, b.render()[0])
    assert not np.array_equal(rgb, c.render()[0])


def test_the_experts_demonstration_succeeds_when_executed_in_either_frame():
    scene = sim.Scene("PB", 1, 16)
    demo = scene.demonstrate()
    assert demo["outcome"].success and demo["outcome"].reason.startswith("success")
    assert demo["motion_world"].shape == demo["motion"].shape == (101, 10)
    np.testing.assert_allclose(
        scene.camera.to_world_motion(demo["motion"]), demo["motion_world"], atol=1e-4
    )
    for motion, frame in ((demo["motion"], "camera"), (demo["motion_world"], "world")):
        outcome = scene.execute(motion, frame=frame)
        assert outcome and outcome.success, outcome.reason
        assert outcome.executed_poses > 0 and len(outcome.final_tcp) == 3
        assert outcome.to_dict()["verdict"]["kind"] == "success"


def test_a_motion_that_stays_put_fails_with_its_reason():
    scene = sim.Scene("RT", 1, 16)
    demo = scene.demonstrate()
    still = np.repeat(demo["motion"][:1], 101, axis=0)
    outcome = scene.execute(still)
    assert not outcome.success and outcome.reason == "condition-not-met"
    garbage = np.zeros((101, 10), np.float32)  # degenerate rotations: every pose invalid
    outcome = scene.execute(garbage)
    assert not outcome.success and outcome.reason.startswith("out-of-control")
    assert outcome.invalid_poses > 10


def test_bad_arguments():
    with pytest.raises(read_rs.InvalidInputError, match="unknown task `XX`"):
        sim.Scene("XX", 0)
    with pytest.raises(read_rs.InvalidInputError, match="resolution"):
        sim.Scene("RT", 0, 0)
    scene = sim.Scene("RT", 0, 16)
    with pytest.raises(read_rs.InvalidInputError, match="frame"):
        scene.execute(np.zeros((101, 10), np.float32), frame="robot")
    with pytest.raises(read_rs.InvalidInputError, match="motion"):
        scene.execute(np.zeros((101, 10), np.float32), frame="world")
    with pytest.raises(read_rs.InvalidInputError, match=r"float32 \[S, 10\]"):
        scene.execute(np.zeros((101, 9), np.float32))
