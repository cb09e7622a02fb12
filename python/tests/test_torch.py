"""The torch adapter: DataLoader batches equal `Windows.batch`, whatever the workers."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import soccerdata  # noqa: E402
from soccerdata.torch import WindowDataset, WindowStream, loader  # noqa: E402


def batches(dl):
    return [{k: v.numpy() if hasattr(v, "numpy") else v for k, v in b.items()} for b in dl]


def assert_equal_batches(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)


@pytest.mark.parametrize("fmt", ["parquet", "sqlite"])
def test_two_workers_yield_the_batches_of_one(datasets, fmt):
    data = WindowDataset(datasets[fmt], history=50, images=True, image_size=32)
    indices = list(range(0, len(data), 7))
    one = batches(loader(data, indices, batch_size=8, shuffle=True, seed=3, num_workers=1))
    two = batches(loader(data, indices, batch_size=8, shuffle=True, seed=3, num_workers=2))
    inline = batches(loader(data, indices, batch_size=8, shuffle=True, seed=3))
    assert_equal_batches(one, two)
    assert_equal_batches(one, inline)
    # Every index once, in the order soccerdata train takes.
    order = soccerdata.Windows.epoch_order(indices, seed=3, epoch=0)
    w = soccerdata.Windows(soccerdata.open(datasets[fmt]), history=50, images=True, image_size=32)
    ticks = np.concatenate([b["tick"] for b in one])
    assert list(ticks) == [w.position(k)[1] for k in order]
    assert one[0]["images"].shape == (8, 10, 32, 32, 3)


def test_the_plain_dataloader_collates_the_same_batches(datasets):
    data = WindowDataset(datasets["parquet"], images=False)
    w = soccerdata.Windows(soccerdata.open(datasets["parquet"]), images=False)
    dl = torch.utils.data.DataLoader(data, batch_size=16, num_workers=2)
    for i, b in enumerate(dl):
        if i == 3:
            break
        want = w.batch(list(range(16 * i, 16 * i + 16)))
        for k, v in want.items():
            np.testing.assert_array_equal(b[k].numpy(), v, err_msg=k)
    assert isinstance(data[0]["joint_state"], torch.Tensor)
    assert data[[0, 1]]["joint_state"].shape == (2, 100, 20)


def test_epochs_reshuffle(datasets):
    data = WindowDataset(datasets["parquet"], images=False, history=10)
    dl = loader(data, batch_size=100, shuffle=True, seed=0)
    first = np.concatenate([b["tick"] for b in batches(dl)])
    dl.sampler.set_epoch(1)
    second = np.concatenate([b["tick"] for b in batches(dl)])
    assert sorted(first) == sorted(second) and list(first) != list(second)


def test_sample_takes_a_window_of_tensors(datasets, model):
    m = soccerdata.Model(model)
    w = m.windows(soccerdata.open(datasets["parquet"]))
    x = w[120]
    tensors = {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in x.items()}
    np.testing.assert_array_equal(soccerdata.sample(m, tensors), soccerdata.sample(m, x))


def test_the_stream_yields_the_loaders_batches_whatever_the_workers(datasets):
    data = WindowDataset(datasets["sqlite"], history=20, images=False)
    indices = list(range(3, len(data), 5))
    want = batches(loader(data, indices, batch_size=10, shuffle=True, seed=4))
    for workers in (0, 2):
        stream = WindowStream(datasets["sqlite"], indices, batch_size=10, shuffle=True, seed=4, history=20, images=False)
        got = batches(torch.utils.data.DataLoader(stream, batch_size=None, num_workers=workers))
        assert_equal_batches(got, want)
    assert len(stream) == len(want)
