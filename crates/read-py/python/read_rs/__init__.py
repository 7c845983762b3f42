"""read_rs: READ motion planning, datasets, cameras and the read-sim benchmark.

The Rust libraries of read-rs behind numpy arrays (see docs/python.md):

- ``Planner.load(model_dir)`` / ``Planner.default()``, ``plan``, ``plan_batch``,
  ``set_database``; each plan a ``Plan`` with the motion in both frames and the timing.
- ``Dataset(dir)``: read-only, indexable, numpy views of the shards; ``DatasetWriter``.
- ``Camera``, ``rot6d_from_matrix``, ``matrix_from_rot6d``.
- ``train(method, data, out, ...)``: resumable training, as ``read-cli train``.
- ``read_rs.sim``: scenes of the benchmark, rendered, demonstrated and executed.

Errors are ``read_rs.Error``: ``InvalidInputError`` (also a ``ValueError``) for bad
input, ``FileError`` (also an ``OSError``) for missing or unreadable files.
"""

from ._read_rs import (
    Camera,
    Dataset,
    DatasetWriter,
    Error,
    FileError,
    InvalidInputError,
    Plan,
    Planner,
    PlanTiming,
    __version__,
    matrix_from_rot6d,
    rot6d_from_matrix,
    train,
    validate_dataset,
)
from . import sim

__all__ = [
    "Camera",
    "Dataset",
    "DatasetWriter",
    "Error",
    "FileError",
    "InvalidInputError",
    "Plan",
    "PlanTiming",
    "Planner",
    "__version__",
    "matrix_from_rot6d",
    "rot6d_from_matrix",
    "sim",
    "train",
    "validate_dataset",
]
