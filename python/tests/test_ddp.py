"""Distributed training: each rank's share of an epoch, and a DDP step over two gloo
processes on loopback against one process on the union of their batches."""

import json
import os
import re
import socket
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import torch.distributed as dist  # noqa: E402
import torch.multiprocessing as mp  # noqa: E402

import soccerdata  # noqa: E402
from conftest import REPO  # noqa: E402
from soccerdata.torch import BatchSampler, WindowDataset, WindowStream, loader  # noqa: E402


def shares(indices, batch_size, world, epoch=0, seed=5, drop_last=False):
    """Every rank's batches of one epoch."""
    out = []
    for rank in range(world):
        s = BatchSampler(
            indices, batch_size, shuffle=True, seed=seed, drop_last=drop_last, rank=rank, world_size=world
        )
        s.set_epoch(epoch)
        out.append(list(s))
    return out


@pytest.mark.parametrize("n", [96, 100, 97, 90])
def test_ranks_share_each_epoch_once(n):
    indices = list(range(1000, 1000 + n))
    ranks = shares(indices, 8, 2)
    # The same number of steps on every rank, each step's batches disjoint.
    assert len(ranks[0]) == len(ranks[1]) == -(-n // 16)
    union = [i for r in ranks for b in r for i in b]
    if n % 16 == 1:
        # One window left for two ranks: the second gets the epoch's first, as
        # DistributedSampler pads.
        assert len(union) == n + 1 and sorted(set(union)) == indices
    else:
        assert sorted(union) == indices
    # Step by step, the ranks' batches together are one process's batch of 16.
    one = list(BatchSampler(indices, 16, shuffle=True, seed=5))
    for step, whole in enumerate(one):
        assert ranks[0][step] + ranks[1][step] == whole or n % 16 == 1
    # Two runs alike; the next epoch another order of the same windows.
    assert shares(indices, 8, 2) == ranks
    again = shares(indices, 8, 2, epoch=1)
    assert again != ranks
    again_union = [i for r in again for b in r for i in b]
    assert len(again_union) == len(union) and sorted(set(again_union)) == indices


def test_drop_last_leaves_out_a_short_last_step_on_every_rank():
    ranks = shares(list(range(100)), 8, 3, drop_last=True)
    assert [len(r) for r in ranks] == [4, 4, 4]
    assert all(len(b) == 8 for r in ranks for b in r)


def test_bad_ranks_are_refused():
    with pytest.raises(ValueError, match="rank=2, world_size=2"):
        BatchSampler(range(10), 2, rank=2, world_size=2)


def test_workers_of_a_rank_yield_that_ranks_batches(datasets):
    path = datasets["parquet"]
    kw = dict(batch_size=8, shuffle=True, seed=1, history=20, images=False, rank=1, world_size=2)
    stream = WindowStream(path, **kw)
    two = [b["tick"].numpy() for b in torch.utils.data.DataLoader(stream, batch_size=None, num_workers=2)]
    data = WindowDataset(path, history=20, images=False)
    inline = [b["tick"].numpy() for b in loader(data, batch_size=8, shuffle=True, seed=1, rank=1, world_size=2)]
    assert len(two) == len(inline) > 0
    for a, b in zip(two, inline):
        np.testing.assert_array_equal(a, b)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def net():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(20 * 40, 32), torch.nn.GELU(), torch.nn.Linear(32, 200))


def loss_of(model, b):
    x = torch.cat([b["joint_state"], b["joint_command_history"]], dim=-1)
    return torch.nn.functional.mse_loss(model(x), b["target"].flatten(1))


def ddp_step(rank, world, port, path, out):
    """One DDP step on this rank's first batch; rank 0 writes the averaged gradient."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), GLOO_SOCKET_IFNAME="lo")
    dist.init_process_group("gloo", rank=rank, world_size=world)
    data = WindowDataset(path, history=20, target=10, images=False)
    # No rank given: the loader takes torch.distributed's.
    batches = loader(data, batch_size=8, shuffle=True, seed=4)
    b = next(iter(batches))
    model = torch.nn.parallel.DistributedDataParallel(net())
    loss_of(model, b).backward()
    if rank == 0:
        torch.save({n: p.grad for n, p in model.module.named_parameters()}, out)
    dist.destroy_process_group()


def test_a_ddp_step_averages_to_one_process_on_the_union_batch(datasets, tmp_path):
    path, out = str(datasets["parquet"]), str(tmp_path / "grads.pt")
    mp.spawn(ddp_step, args=(2, free_port(), path, out), nprocs=2, join=True)
    ddp = torch.load(out)
    data = WindowDataset(path, history=20, target=10, images=False)
    union = next(iter(loader(data, batch_size=16, shuffle=True, seed=4)))
    model = net()
    loss_of(model, union).backward()
    for name, p in model.named_parameters():
        torch.testing.assert_close(ddp[name], p.grad, rtol=1e-5, atol=1e-7, msg=name)


def test_the_pages_ddp_script_trains_over_two_ranks(datasets, tmp_path):
    page = (REPO / "docs" / "python.md").read_text()
    (script,) = re.findall(r"```py\n(.*?)```", page, flags=re.S)
    (tmp_path / "ddp_train.py").write_text(script)
    env = dict(os.environ, GLOO_SOCKET_IFNAME="lo", OMP_NUM_THREADS="1")
    run = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2",
         "--master-addr", "127.0.0.1", "--master-port", str(free_port()),
         str(tmp_path / "ddp_train.py"), str(datasets["parquet"])],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    losses = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    assert [x["epoch"] for x in losses] == [0, 1, 2], run.stdout
    assert losses[-1]["loss"] < 0.7 * losses[0]["loss"], losses
