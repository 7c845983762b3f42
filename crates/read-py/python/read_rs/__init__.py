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

import os as _os

# candle's element-wise maps run on a pool of CANDLE_NUM_THREADS - 1 spinning workers, which
# on a two-core machine take the core a second training shard needs (docs/performance.md,
# "Sharded steps"); as read-cli, run without them unless the caller chose a count. Read
# lazily by the extension, so setting it before the first call is enough.
_os.environ.setdefault("CANDLE_NUM_THREADS", "1")
# The extension also keeps freed tensor memory in glibc's heap when it loads
# (read_nets::retain_freed_memory), unless MALLOC_* variables or a glibc.malloc tunable
# say otherwise.

from ._read_rs import (  # noqa: E402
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
    train_config_routes,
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
    "train_config_routes",
    "validate_dataset",
]
