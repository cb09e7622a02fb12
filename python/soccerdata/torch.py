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
import torch.distributed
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


def _world(rank: Optional[int], world_size: Optional[int]) -> "tuple[int, int]":
    """The rank and world size given, else those of `torch.distributed` when its process
    group is initialised, else one process."""
    dist = torch.distributed
    if dist.is_available() and dist.is_initialized():
        rank = dist.get_rank() if rank is None else rank
        world_size = dist.get_world_size() if world_size is None else world_size
    rank = 0 if rank is None else int(rank)
    world_size = 1 if world_size is None else int(world_size)
    if world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(f"rank={rank}, world_size={world_size}: need 0 <= rank < world_size")
    return rank, world_size


class BatchSampler(torch.utils.data.Sampler):
    """Index lists of `batch_size` from `indices`; with `shuffle`, each epoch in the order
    `soccerdata train` takes (`Windows.epoch_order`: seed and epoch, set by `set_epoch`).

    Across the `world_size` processes of a distributed run (given, or `torch.distributed`'s
    when initialised), every step takes the next `batch_size * world_size` windows of the
    epoch's order and rank `r` the `r`-th of its `world_size` parts: the ranks' batches are
    disjoint, together they are the epoch's windows once, every rank takes the same number
    of steps (as DDP needs), and the union of a step's batches is the batch one process
    with `batch_size * world_size` takes. A last step with fewer windows than ranks is
    filled from the start of the epoch's order, as `DistributedSampler` pads; with
    `drop_last` a last step short of `batch_size * world_size` is left out."""

    def __init__(
        self,
        indices: Sequence[int],
        batch_size: int,
        *,
        shuffle: bool = False,
        seed: int = 0,
        drop_last: bool = False,
        rank: Optional[int] = None,
        world_size: Optional[int] = None,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size}: take 1 or more")
        self.indices = [int(i) for i in indices]
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.drop_last = drop_last
        self.rank, self.world_size = _world(rank, world_size)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose order the next pass takes."""
        self.epoch = epoch

    def __iter__(self) -> Iterator[List[int]]:
        order = self.indices
        if self.shuffle:
            order = Windows.epoch_order(order, seed=self.seed, epoch=self.epoch)
        step, ranks = self.batch_size * self.world_size, self.world_size
        short = len(order) % step
        if short and short < ranks and not self.drop_last:
            order = order + (order * ranks)[: ranks - short]
        for i in range(len(self)):
            chunk = order[i * step : (i + 1) * step]
            share, extra = divmod(len(chunk), ranks)
            start = self.rank * share + min(self.rank, extra)
            yield chunk[start : start + share + (self.rank < extra)]

    def __len__(self) -> int:
        n, step = len(self.indices), self.batch_size * self.world_size
        return n // step if self.drop_last else -(-n // step)


class WindowStream(torch.utils.data.IterableDataset):
    """Whole batches as a stream, for `DataLoader(stream, batch_size=None, num_workers=n)`:
    the batches of `indices` (default: every window), in the order `soccerdata train` takes
    with `shuffle` (`set_epoch` picks the epoch), this rank's share of them in a distributed
    run (see `BatchSampler`). Worker `i` of `n` builds batches `i`, `i + n`, ...; torch
    takes them from the workers in turn, so any number of workers yields the same batches
    in the same order. Takes `Windows`' keyword arguments."""

    def __init__(
        self,
        path: "os.PathLike[str] | str",
        indices: Optional[Sequence[int]] = None,
        *,
        batch_size: int,
        shuffle: bool = False,
        seed: int = 0,
        drop_last: bool = False,
        rank: Optional[int] = None,
        world_size: Optional[int] = None,
        **spec: Any,
    ) -> None:
        self.data = WindowDataset(path, **spec)
        every = range(len(self.data)) if indices is None else indices
        self.sampler = BatchSampler(
            every,
            batch_size,
            shuffle=shuffle,
            seed=seed,
            drop_last=drop_last,
            rank=rank,
            world_size=world_size,
        )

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
    rank: Optional[int] = None,
    world_size: Optional[int] = None,
    **kwargs: Any,
) -> torch.utils.data.DataLoader:
    """A `DataLoader` whose every item is a whole batch built by one Rust call (each worker
    builds whole batches), over `indices` (default: every window); in a distributed run
    this rank's share of every epoch (see `BatchSampler`). Other keyword arguments go to
    `DataLoader` (`pin_memory`, `prefetch_factor`, ...)."""
    sampler = BatchSampler(
        range(len(dataset)) if indices is None else indices,
        batch_size,
        shuffle=shuffle,
        seed=seed,
        drop_last=drop_last,
        rank=rank,
        world_size=world_size,
    )
    return torch.utils.data.DataLoader(
        dataset, batch_size=None, sampler=sampler, num_workers=num_workers, **kwargs
    )
