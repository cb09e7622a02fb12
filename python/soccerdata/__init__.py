"""soccerdata from Python: robot-soccer recordings as training windows.

The Rust library does the work; this package hands its results out as NumPy arrays::

    import soccerdata
    ds = soccerdata.open("dataset")              # Parquet directory or SQLite file
    ds.recordings, ds.stats()                    # metadata; `soccerdata stats --json`
    w = soccerdata.Windows(ds, history=100, target=10, images=True)
    x = w[0]                                     # one window: a dict of arrays
    b = w.batch([0, 1, 2])                       # the same fields with a batch axis

`soccerdata.torch` adapts windows to `torch.utils.data` (torch is imported only there).
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Union

import numpy as np

from ._soccerdata import (
    GAME_STATES,
    JOINT_NAMES,
    Dataset,
    Model,
    SoccerdataError,
    Windows,
    import_bags,
)

__all__ = [
    "GAME_STATES",
    "JOINT_NAMES",
    "Dataset",
    "Model",
    "SoccerdataError",
    "Windows",
    "import_bags",
    "open",
    "sample",
]

PathLike = Union[str, "os.PathLike[str]"]


def open(path: PathLike) -> Dataset:  # noqa: A001 - the package's entry point, as `soccerdata.open`
    """Opens a dataset: a Parquet directory or a SQLite file, ours or SoccerDiffusion's."""
    return Dataset(path)


def sample(
    model: Union[Model, PathLike],
    window: Dict[str, Any],
    *,
    samples: Optional[int] = None,
    steps: Optional[int] = None,
    seed: int = 0,
) -> np.ndarray:
    """Sampled future joint commands in radians for `window` (a dict as `Windows[k]` or
    `Windows.batch` hands out, NumPy arrays or CPU torch tensors): `[target, 20]` for one
    window, `[batch, target, 20]` for a batch, `[samples, target, 20]` with `samples=n`.
    `model` is a `Model` or a model directory; `model.windows(dataset)` serves windows in
    the model's shape. `steps` sets a teacher's DDIM steps (a distilled model takes one)."""
    if not isinstance(model, Model):
        model = Model(os.fspath(model))
    arrays = {k: _array(v) for k, v in window.items()}
    return model._sample(arrays, samples=samples, steps=steps, seed=seed)


def _array(v: Any) -> Any:
    """A field as the Rust side reads it: contiguous NumPy arrays, ints as they are."""
    if isinstance(v, (int, np.integer)):
        return int(v)
    if hasattr(v, "detach"):  # a torch tensor
        v = v.detach().cpu().numpy()
    a = np.asarray(v)
    if a.ndim == 0 and a.dtype.kind in "iu":
        return int(a)
    return np.ascontiguousarray(a)
