"""docs/examples/write_dataset.py (read_rs.DatasetWriter) writes the dataset that the
format's numpy-only reference, write_dataset_numpy.py, writes by hand."""

import importlib.util
import subprocess
import sys

import numpy as np
import pytest

import read_rs

from conftest import REPO

EXAMPLES = REPO / "docs" / "examples"


def test_the_read_rs_example_writes_the_numpy_references_dataset(tmp_path):
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "write_dataset.py"), str(tmp_path / "rs")],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "6 episodes, problems: none" in done.stdout
    ours = read_rs.Dataset(tmp_path / "rs")
    assert len(ours) == 6 and len(ours.manifest["shards"]) == 2
    if importlib.util.find_spec("safetensors") is None:
        pytest.skip("safetensors is not installed: the numpy reference cannot run")
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "write_dataset_numpy.py"), str(tmp_path / "np")],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stderr
    reference = read_rs.Dataset(tmp_path / "np")
    assert ours.camera == reference.camera
    for key in ("task", "split", "count", "image", "depth", "horizon", "episodes"):
        assert ours.manifest[key] == reference.manifest[key], key
    for i in range(6):
        a, b = ours[i], reference[i]
        for key in ("rgb", "depth", "motion_world"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        # numpy's projection and read-motion's agree to float32 rounding.
        np.testing.assert_allclose(a["motion"], b["motion"], atol=1e-5)


def test_the_pca_example_reconstructs_its_own_training_motions_exactly_at_full_rank(sim_dataset):
    # Six motions span five directions about their mean: five components return them.
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "motion_pca.py"), str(sim_dataset), str(sim_dataset)],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stderr
    rows = {int(line.split()[0]): [float(x) for x in line.split()[1:]]
            for line in done.stdout.splitlines()[2:]}
    assert rows[0][0] > 1e-3, "the mean motion is not every motion"
    assert all(e < 1e-6 for k in rows if k >= 6 for e in rows[k]), rows


def test_write_dataset_is_still_importable_from_its_old_module_without_read_rs():
    probe = (
        "import sys; sys.modules['read_rs'] = None; "
        f"sys.path.insert(0, {str(EXAMPLES)!r}); "
        "from write_dataset import write_dataset; import write_dataset_numpy; "
        "assert write_dataset is write_dataset_numpy.write_dataset; print('ok')"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
