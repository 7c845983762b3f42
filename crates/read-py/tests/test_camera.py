"""read_rs.Camera and the 6D rotation helpers against read-motion's conventions."""

import numpy as np
import pytest

import read_rs
from read_rs import sim


def front_camera():
    return read_rs.Camera.look_at(
        eye=(1.5, 0.0, 0.9), target=(0.35, 0.0, 0.3), vertical_fov_deg=50.0, width=16, height=16
    )


def test_look_at_is_the_benchmarks_front_camera():
    assert front_camera() == sim.Scene("RT", 0, 16).camera
    assert front_camera() != sim.Scene("RT", 0, 32).camera


def test_world_from_camera_is_rigid_and_looks_at_the_target():
    m = front_camera().world_from_camera
    assert m.shape == (4, 4) and m.dtype == np.float64
    r = m[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], [1.5, 0.0, 0.9])
    forward = r[:, 2]
    to_target = np.array([0.35, 0.0, 0.3]) - np.array([1.5, 0.0, 0.9])
    np.testing.assert_allclose(forward, to_target / np.linalg.norm(to_target), atol=1e-12)


def test_the_target_projects_to_the_image_centre_and_back():
    camera = front_camera()
    u, v, z = camera.project([0.35, 0.0, 0.3])
    assert abs(u) < 1e-12 and abs(v) < 1e-12
    assert z == pytest.approx(np.linalg.norm([1.15, 0.0, 0.6]))
    points = np.array([[0.3, 0.1, 0.0], [0.5, -0.2, 0.4]])
    uvz = camera.project(points)
    assert uvz.shape == (2, 3)
    np.testing.assert_allclose(camera.unproject(uvz), points, atol=1e-12)


def test_a_point_behind_the_camera_is_an_error_naming_it():
    with pytest.raises(read_rs.InvalidInputError, match="point 1"):
        front_camera().project([[0.3, 0.0, 0.0], [3.0, 0.0, 1.5]])


def test_constructor_and_dict_round_trip():
    camera = front_camera()
    again = read_rs.Camera(
        camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
        camera.world_from_camera,
    )
    np.testing.assert_allclose(again.world_from_camera, camera.world_from_camera, atol=1e-12)
    # The dict stores the matrix; the camera keeps a quaternion: equal to rounding.
    back = read_rs.Camera.from_dict(camera.to_dict())
    assert (back.fx, back.fy, back.cx, back.cy, back.width, back.height) == (
        camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height
    )
    np.testing.assert_allclose(back.world_from_camera, camera.world_from_camera, atol=1e-12)


def test_bad_cameras_are_refused():
    m = np.eye(4)
    m[0, 0] = 2.0
    with pytest.raises(read_rs.InvalidInputError, match="rigid"):
        read_rs.Camera(50, 50, 7.5, 7.5, 16, 16, m)
    with pytest.raises(ValueError, match="focal"):
        read_rs.Camera(-1, 50, 7.5, 7.5, 16, 16, np.eye(4))
    with pytest.raises(read_rs.InvalidInputError, match="4 x 4"):
        read_rs.Camera(50, 50, 7.5, 7.5, 16, 16, np.eye(3))
    with pytest.raises(read_rs.InvalidInputError, match="coincide"):
        read_rs.Camera.look_at((1, 1, 1), (1, 1, 1))
    with pytest.raises(read_rs.InvalidInputError, match="camera"):
        read_rs.Camera.from_dict({"not": "a camera"})


def random_rotations(n, rng):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def test_rot6d_is_the_first_two_rows_and_round_trips():
    rng = np.random.default_rng(0)
    rotations = random_rotations(20, rng).reshape(4, 5, 3, 3)
    r6 = read_rs.rot6d_from_matrix(rotations)
    assert r6.shape == (4, 5, 6)
    np.testing.assert_array_equal(r6, rotations[..., :2, :].reshape(4, 5, 6))
    np.testing.assert_allclose(read_rs.matrix_from_rot6d(r6), rotations, atol=1e-12)
    # A single one, and a list: Gram-Schmidt repairs a scaled, skewed pair of rows.
    m = read_rs.matrix_from_rot6d([2.0, 0.0, 0.0, 0.5, 3.0, 0.0])
    np.testing.assert_allclose(m, np.eye(3), atol=1e-12)


def test_a_degenerate_rot6d_is_an_error_naming_the_row():
    with pytest.raises(read_rs.InvalidInputError, match="r6 row 1"):
        read_rs.matrix_from_rot6d([[1, 0, 0, 0, 1, 0], [1, 0, 0, 2, 0, 0]])
    with pytest.raises(read_rs.InvalidInputError, match=r"\[\.\.\., 6\]"):
        read_rs.matrix_from_rot6d(np.zeros((2, 5)))


def test_motions_convert_between_frames_as_datasets_store_them(sim_dataset):
    dataset = read_rs.Dataset(sim_dataset)
    episode = dataset[0]
    camera = dataset.camera
    np.testing.assert_allclose(
        camera.to_camera_motion(episode["motion_world"]), episode["motion"], atol=1e-4
    )
    np.testing.assert_allclose(
        camera.to_world_motion(episode["motion"]), episode["motion_world"], atol=1e-4
    )
    with pytest.raises(read_rs.InvalidInputError, match=r"float32 \[S, 10\]"):
        camera.to_world_motion(episode["motion"].astype(np.float64))
