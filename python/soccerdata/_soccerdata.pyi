"""Type stubs of the compiled module `soccerdata._soccerdata` (python/src/)."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

_Path = Union[str, "os.PathLike[str]"]

GAME_STATES: List[str]
"""The game states in the order of their codes (`window["game_state"]`)."""

JOINT_NAMES: List[str]
"""The 20 joints in the canonical order of every joint axis."""

class SoccerdataError(Exception):
    """An error of the soccerdata library: its message names the file and what is wrong."""

class Dataset:
    """A dataset on disk: a Parquet directory or a SQLite file (ours or SoccerDiffusion's)."""

    def __init__(self, path: _Path) -> None: ...
    @property
    def path(self) -> str: ...
    @property
    def format(self) -> str:
        """`"parquet"` or `"sqlite"`."""
    def __len__(self) -> int:
        """Recordings in the dataset."""
    @property
    def recordings(self) -> List[Dict[str, Any]]:
        """Each recording's metadata (name, team, robot, location, topics, import report),
        `ticks` (50 Hz), `frames` (kept camera frames) and `duration_s`."""
    def stats(self) -> Dict[str, Any]:
        """`soccerdata stats --json`: the paper's Table 1, by team, by event, per recording."""

class Windows:
    """The training windows of a dataset under one spec (DESIGN §6): for window `k` with
    "now" at tick `i`, the history is ticks `[i - history, i)`, the newest `image_history`
    kept frames at or before tick `i - 1`, and the target the commands at
    `[i, i + target)`. Windows are numbered over all recordings, `stride` ticks apart.

    `w[k]` is one window and `w.batch(ks)` several stacked along a leading axis, as dicts:

    - `recording`, `tick`, `tick_time_ns`: where the window is (ints; arrays in a batch)
    - `game_state`: its code (`GAME_STATES[code]` is the name)
    - `joint_state`, `joint_command_history`: float32 `[history, 20]`, radians
    - `rotation`: float32 `[history, dims]` (`orientation`: quaternion x y z w, axis-angle,
      roll-pitch or five-d)
    - `pad`: bool `[history]`, true where a step lies before the recording
    - `target`: float32 `[target, 20]`
    - `image_times_ns`: int64 `[image_history]` (0 where padded), `image_pad`: bool
    - `images`: uint8 `[image_history, side, side, 3]` RGB (with `images=True`)
    - `features`: float32 `[image_history, feature_dims]` (with `images="features"`)

    `images="features"` hands out the feature vectors `soccerdata embed` stored; with
    `skip_still`, the windows `soccerdata filter` marked standing still are left out.
    `threads` (0: one per core) builds batches in parallel.
    """

    def __init__(
        self,
        dataset: Dataset,
        *,
        history: int = 100,
        target: int = 10,
        stride: int = 1,
        images: Union[bool, str] = True,
        image_history: int = 10,
        image_size: int = 224,
        padding: str = "zeros",
        orientation: str = "quaternion",
        skip_still: bool = False,
        threads: int = 0,
    ) -> None: ...
    def __len__(self) -> int: ...
    def __getitem__(self, k: int) -> Dict[str, Any]: ...
    def batch(self, indices: Sequence[int]) -> Dict[str, Any]: ...
    def position(self, k: int) -> Tuple[int, int]:
        """(recording, tick) of window `k`."""
    def split(self, validation: float = 0.1, seed: int = 0) -> Tuple[List[int], List[int]]:
        """(train, validation) window indices, split by recording as `soccerdata train` does."""
    @staticmethod
    def epoch_order(indices: Sequence[int], *, seed: int = 0, epoch: int = 0) -> List[int]:
        """`indices` in the order epoch `epoch` of a run seeded `seed` takes them."""
    @property
    def feature_dims(self) -> int:
        """Floats per frame of the features handed out (0 without `images="features"`)."""

class Model:
    """A model directory written by `soccerdata train` or `soccerdata distill`."""

    def __init__(self, path: _Path) -> None: ...
    @property
    def path(self) -> str: ...
    @property
    def distilled(self) -> bool: ...
    def windows(self, dataset: Dataset, *, threads: int = 0) -> Windows:
        """The windows of `dataset` as this model takes them, every tick."""
    @property
    def config(self) -> Dict[str, Any]:
        """The resolved `config.json` (model, train, distill)."""
    def _sample(
        self,
        window: Dict[str, Any],
        *,
        samples: Optional[int] = None,
        steps: Optional[int] = None,
        seed: int = 0,
    ) -> np.ndarray: ...

def import_bags(
    bags: Sequence[_Path],
    *,
    profile: str,
    out: _Path,
    format: str = "parquet",
    images: bool = True,
    force: bool = False,
    jpeg_quality: int = 90,
    location: Optional[str] = None,
    strict: bool = True,
) -> List[Dict[str, Any]]:
    """Imports bags (.mcap, .db3 or rosbag2 directories) into the dataset `out` (a
    directory for `format="parquet"`, a file for `"sqlite"`), as `soccerdata import` does,
    with a progress bar on stderr; returns each bag's outcome (`status`: imported, skipped
    or failed; `recordings`; `reason`). `profile` is a shipped profile (`bit-bots`,
    `generic-ros2`) or a profile `.toml`. A bag already imported is skipped unless
    `force`. With `strict`, a failed bag raises `SoccerdataError` once the others are
    imported."""
