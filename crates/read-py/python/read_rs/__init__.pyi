"""Type stubs of read_rs (the native module read_rs._read_rs)."""

from collections.abc import Callable, Sequence
from os import PathLike
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import numpy.typing as npt

from . import sim as sim

__version__: str

_Path = Union[str, PathLike[str]]
_Float64 = npt.ArrayLike

class Error(Exception):
    """Every error read_rs raises: the Rust library's message, with its causes."""

class InvalidInputError(Error, ValueError):
    """Bad input: a wrong shape, dtype or value, an invalid dataset or model, an unknown task."""

class FileError(Error, OSError):
    """A file or directory that is missing, cannot be read or written, or is in the way."""

class Camera:
    """A pinhole camera: intrinsics and world_from_camera (x right, y down, z forward)."""

    def __init__(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        world_from_camera: _Float64,
    ) -> None: ...
    @staticmethod
    def look_at(
        eye: Sequence[float],
        target: Sequence[float],
        up: tuple[float, float, float] = (0.0, 0.0, 1.0),
        vertical_fov_deg: float = 50.0,
        width: int = 64,
        height: int = 64,
    ) -> Camera: ...
    @staticmethod
    def from_dict(camera: dict[str, Any]) -> Camera: ...
    def to_dict(self) -> dict[str, Any]: ...
    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def world_from_camera(self) -> npt.NDArray[np.float64]: ...
    def project(self, points: _Float64) -> npt.NDArray[np.float64]:
        """World points [3] or [N, 3] to (u, v, z) rows; u, v in [-1, 1] over the image."""
    def unproject(self, uvz: _Float64) -> npt.NDArray[np.float64]:
        """(u, v, z) rows [3] or [N, 3] to world points."""
    def to_camera_motion(self, motion_world: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """A world-frame motion float32 [S, 10] in the camera frame (u, v, z, r6, grip)."""
    def to_world_motion(self, motion: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """A camera-frame motion float32 [S, 10] in the world (x, y, z, r6, grip)."""

def rot6d_from_matrix(matrix: _Float64) -> npt.NDArray[np.float64]:
    """[..., 3, 3] rotation matrices to [..., 6]: their first two rows."""

def matrix_from_rot6d(r6: _Float64) -> npt.NDArray[np.float64]:
    """[..., 6] 6D rotations to [..., 3, 3] matrices (Gram-Schmidt on the two rows)."""

class Dataset:
    """A dataset directory, opened and checked; read-only numpy views of its shards."""

    def __init__(self, dir: _Path) -> None: ...
    def __len__(self) -> int: ...
    def __getitem__(self, index: int) -> dict[str, Any]:
        """Episode `index`: rgb, depth, motion, motion_world (read-only views), index, seed, description."""
    def network_image(self, index: int) -> npt.NDArray[np.float32]:
        """Episode `index`'s float32 [H, W, 4] network input."""
    @property
    def manifest(self) -> dict[str, Any]: ...
    @property
    def dir(self) -> Path: ...
    @property
    def task(self) -> str: ...
    @property
    def split(self) -> str: ...
    @property
    def camera(self) -> Camera: ...
    @property
    def depth_range(self) -> tuple[float, float]: ...
    @property
    def image_size(self) -> tuple[int, int]: ...
    @property
    def horizon(self) -> int: ...
    def validate(self) -> list[str]:
        """Every problem a full check finds, as messages; empty when valid."""

def validate_dataset(dir: _Path) -> list[str]:
    """Every problem in the dataset at `dir`, including those that keep it from opening."""

class DatasetWriter:
    """Streams episodes into a new dataset directory with the Rust writer's checks."""

    def __init__(
        self,
        dir: _Path,
        *,
        task: str,
        split: str,
        camera: Camera,
        depth_range: tuple[float, float],
        horizon: int = 101,
        shard_episodes: int = 128,
        replace: bool = False,
    ) -> None: ...
    def push(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.float32],
        motion_world: npt.NDArray[np.float32],
        *,
        seed: int,
        description: str = "",
    ) -> int:
        """Adds one episode and returns its index."""
    def finish(self) -> dict[str, Any]:
        """Writes the last shard and the manifest; returns the manifest."""
    def __len__(self) -> int: ...
    def __enter__(self) -> DatasetWriter: ...
    def __exit__(self, kind: Any, value: Any, traceback: Any) -> bool: ...

class PlanTiming:
    encode_ms: float
    retrieval_ms: float
    refinement_ms: float
    total_ms: float

class Plan:
    """A planned motion in both frames, the retrieved motion it started from, the timing."""

    motion_camera: npt.NDArray[np.float32]
    motion_world: npt.NDArray[np.float32]
    retrieved_camera: npt.NDArray[np.float32]
    retrieved_world: npt.NDArray[np.float32]
    retrieved_index: int
    retrieved_score: float
    timing: PlanTiming

class Planner:
    """A trained READ, READ-O or READ-L planner with its retrieval database."""

    @staticmethod
    def load(model_dir: _Path) -> Planner: ...
    @staticmethod
    def default() -> Planner:
        """The embedded default model (READ, small, reach_target, 64 x 64)."""
    def plan(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.float32],
        steps: Optional[int] = None,
        depth_range: Optional[tuple[float, float]] = None,
        seed: Optional[int] = None,
    ) -> Plan: ...
    def plan_samples(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.float32],
        samples: int,
        steps: Optional[int] = None,
        depth_range: Optional[tuple[float, float]] = None,
        seed: Optional[int] = None,
    ) -> list[Plan]:
        """`samples` draws of the diffusion's noise for one observation: draw k is
        `plan(rgb, depth, seed=S + k)`, S = `seed` or the model's."""
    def plan_batch(
        self,
        rgb: Union[npt.NDArray[np.uint8], Sequence[npt.NDArray[np.uint8]]],
        depth: Union[npt.NDArray[np.float32], Sequence[npt.NDArray[np.float32]]],
        steps: Optional[int] = None,
        depth_range: Optional[tuple[float, float]] = None,
        seed: Optional[int] = None,
    ) -> list[Plan]: ...
    def set_database(self, dataset_dir: _Path) -> None: ...
    @property
    def method(self) -> str: ...
    @property
    def inference_steps(self) -> int: ...
    @property
    def image_size(self) -> tuple[int, int]: ...
    @property
    def horizon(self) -> int: ...
    @property
    def camera(self) -> Camera: ...
    @property
    def depth_range(self) -> Optional[tuple[float, float]]: ...
    @property
    def task(self) -> Optional[str]: ...
    @property
    def database_len(self) -> int: ...

def train_config_routes() -> list[tuple[str, list[str]]]:
    """Each field of the training config and the keywords of `train` that set it."""
    ...

def train(
    method: str,
    data: _Path,
    out: _Path,
    *,
    preset: str = "small",
    recipe: Optional[str] = None,
    steps: Optional[int] = None,
    vae_steps: Optional[int] = None,
    batch_size: Optional[int] = None,
    learning_rate: Optional[float] = None,
    lr_schedule: Optional[str] = None,
    warmup_steps: Optional[int] = None,
    final_lr_fraction: Optional[float] = None,
    ema: Optional[float] = None,
    inference_steps: Optional[int] = None,
    neighbours: Optional[int] = None,
    lambda_: Optional[float] = None,
    theta_max: Optional[float] = None,
    theta0: Optional[float] = None,
    solver: Optional[str] = None,
    validation: Optional[_Path] = None,
    validation_success: bool = False,
    validate_every: Optional[int] = None,
    select: Optional[str] = None,
    experimental: Optional[dict[str, Optional[float]]] = None,
    vae_kl_weight: Optional[float] = None,
    guidance_weight: Optional[float] = None,
    shards: Optional[int] = None,
    vae_from: Optional[_Path] = None,
    seed: int = 0,
    checkpoint_every: Optional[int] = None,
    checkpoint: Optional[_Path] = None,
    resume: bool = False,
    discard_checkpoint: bool = False,
    progress: bool = True,
    callback: Optional[Callable[[int, int, Optional[float]], Any]] = None,
) -> dict[str, Any]:
    """Trains a model directory as read-cli train does (the same options, checks and
    files; `steps` is read-cli's --train-steps, `lambda_` its --lambda); resumable from
    its checkpoint. With `validation`, validates every `validate_every` steps and keeps
    the weights `select` chooses ("last", "best", "best-success"); the summary's `chosen`
    says why, `kept_beside` names the other candidate's subdirectory."""
