"""Windows as `torch.utils.data` datasets, for `DataLoader` with any number of workers.

Each worker process opens its own dataset handle (a handle does not survive `fork`), and
batches are built whole by the Rust side (`Windows.batch`) rather than window by window::

    from soccerdata.torch import WindowDataset, loader
    data = WindowDataset("dataset", history=100, target=10, images=True)
    train, val = data.split(0.1)
    for batch in loader(data, train, batch_size=64, shuffle=True, seed=0, num_workers=2):
        batch["joint_state"]  # torch.Tensor [64, 100, 20]
"""

from __future__ import annotations

import os
from typing import Any, Dict, Iterator, List, Optional, Sequence

import numpy as np
import torch
import torch.utils.data

from . import Dataset, Windows

__all__ = ["WindowDataset", "WindowStream", "BatchSampler", "loader"]


def _tensors(d: Dict[str, Any]) -> Dict[str, Any]:
    """Arrays as tensors sharing their memory; ints stay ints (default collation stacks them)."""
    return {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in d.items()}


class WindowDataset(torch.utils.data.Dataset):
    """A map-style dataset of windows: `ds[k]` is window `k` as tensors, `ds[[k1, k2]]` a
    whole batch with a leading axis. Takes `Windows`' keyword arguments (history, target,
    stride, images, image_history, image_size, padding, orientation, skip_still, threads)."""

    def __init__(self, path: "os.PathLike[str] | str", **spec: Any) -> None:
        self.path = os.fspath(path)
        self.spec = dict(spec)
        self._pid: Optional[int] = None
        self._windows: Optional[Windows] = None
        self._len = len(self.windows)

    @property
    def windows(self) -> Windows:
        """This process's `Windows` (opened on first use in each process)."""
        if self._windows is None or self._pid != os.getpid():
            self._windows = Windows(Dataset(self.path), **self.spec)
            self._pid = os.getpid()
        return self._windows

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, index: Any) -> Dict[str, Any]:
        if isinstance(index, (list, tuple, range, np.ndarray, torch.Tensor)):
            return _tensors(self.windows.batch([int(i) for i in index]))
        return _tensors(self.windows[int(index)])

    def __getitems__(self, indices: List[int]) -> List[Dict[str, Any]]:
        # DataLoader's batched fetch (batch_size set): one Rust batch, split back into
        # windows for the collate function.
        b = self.windows.batch([int(i) for i in indices])
        return [
            _tensors({k: v[i] if isinstance(v, np.ndarray) else v for k, v in b.items()})
            for i in range(len(indices))
        ]

    def split(self, validation: float = 0.1, seed: int = 0) -> "tuple[List[int], List[int]]":
        """(train, validation) window indices, split by recording as `soccerdata train` does."""
        return self.windows.split(validation, seed)

    def __getstate__(self) -> Dict[str, Any]:
        # Pickled for spawned workers: the path and the spec, never the handle.
        state = self.__dict__.copy()
        state["_windows"] = None
        state["_pid"] = None
        return state


class BatchSampler(torch.utils.data.Sampler):
    """Index lists of `batch_size` from `indices`; with `shuffle`, each epoch in the order
    `soccerdata train` takes (`Windows.epoch_order`: seed and epoch, set by `set_epoch`)."""

    def __init__(
        self,
        indices: Sequence[int],
        batch_size: int,
        *,
        shuffle: bool = False,
        seed: int = 0,
        drop_last: bool = False,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size}: take 1 or more")
        self.indices = [int(i) for i in indices]
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.drop_last = drop_last
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose order the next pass takes."""
        self.epoch = epoch

    def __iter__(self) -> Iterator[List[int]]:
        order = self.indices
        if self.shuffle:
            order = Windows.epoch_order(order, seed=self.seed, epoch=self.epoch)
        for start in range(0, len(order), self.batch_size):
            chunk = order[start : start + self.batch_size]
            if len(chunk) < self.batch_size and self.drop_last:
                return
            yield chunk

    def __len__(self) -> int:
        n = len(self.indices)
        return n // self.batch_size if self.drop_last else -(-n // self.batch_size)


class WindowStream(torch.utils.data.IterableDataset):
    """Whole batches as a stream, for `DataLoader(stream, batch_size=None, num_workers=n)`:
    the batches of `indices` (default: every window), in the order `soccerdata train` takes
    with `shuffle` (`set_epoch` picks the epoch). Worker `i` of `n` builds batches `i`,
    `i + n`, ...; torch takes them from the workers in turn, so any number of workers yields
    the same batches in the same order. Takes `Windows`' keyword arguments."""

    def __init__(
        self,
        path: "os.PathLike[str] | str",
        indices: Optional[Sequence[int]] = None,
        *,
        batch_size: int,
        shuffle: bool = False,
        seed: int = 0,
        drop_last: bool = False,
        **spec: Any,
    ) -> None:
        self.data = WindowDataset(path, **spec)
        every = range(len(self.data)) if indices is None else indices
        self.sampler = BatchSampler(every, batch_size, shuffle=shuffle, seed=seed, drop_last=drop_last)

    def set_epoch(self, epoch: int) -> None:
        self.sampler.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.sampler)

    def __iter__(self) -> Iterator[Dict[str, Any]]:
        info = torch.utils.data.get_worker_info()
        mine, workers = (0, 1) if info is None else (info.id, info.num_workers)
        for i, batch in enumerate(self.sampler):
            if i % workers == mine:
                yield self.data[batch]


def loader(
    dataset: WindowDataset,
    indices: Optional[Sequence[int]] = None,
    *,
    batch_size: int,
    shuffle: bool = False,
    seed: int = 0,
    drop_last: bool = False,
    num_workers: int = 0,
    **kwargs: Any,
) -> torch.utils.data.DataLoader:
    """A `DataLoader` whose every item is a whole batch built by one Rust call (each worker
    builds whole batches), over `indices` (default: every window). Other keyword
    arguments go to `DataLoader` (`pin_memory`, `prefetch_factor`, ...)."""
    sampler = BatchSampler(
        range(len(dataset)) if indices is None else indices,
        batch_size,
        shuffle=shuffle,
        seed=seed,
        drop_last=drop_last,
    )
    return torch.utils.data.DataLoader(
        dataset, batch_size=None, sampler=sampler, num_workers=num_workers, **kwargs
    )
