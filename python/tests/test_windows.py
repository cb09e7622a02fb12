"""Windows from Python equal `soccerdata window --json`, field by field, in both formats."""

import numpy as np
import pytest

import soccerdata
from conftest import cli_json


def json_window(path, dataset, w, k, **spec):
    """`window --json` of the window `w[k]`: its recording's name and index in it."""
    recording, tick = w.position(k)
    name = dataset.recordings[recording]["name"]
    stride = spec.get("stride", 1)
    assert tick % stride == 0
    args = ["window", path, "--recording", name, "--index", tick // stride]
    for key in ("history", "target", "stride", "orientation"):
        if key in spec:
            args += [f"--{key}", spec[key]]
    return cli_json(*args)


def assert_same(ours, theirs, dims):
    assert ours["tick"] == theirs["tick"]
    assert ours["tick_time_ns"] == theirs["tick_time_ns"]
    assert soccerdata.GAME_STATES[ours["game_state"]] == theirs["game_state"]
    for field in ("joint_state", "joint_command_history", "rotation", "target"):
        want = np.array(theirs[field], dtype=np.float32)
        assert ours[field].dtype == np.float32
        np.testing.assert_array_equal(ours[field], want, err_msg=field)
    assert ours["rotation"].shape[-1] == dims
    np.testing.assert_array_equal(ours["pad"], np.array(theirs["pad"], dtype=bool))
    times = theirs["image_times_ns"]
    np.testing.assert_array_equal(ours["image_pad"], [t is None for t in times])
    np.testing.assert_array_equal(
        ours["image_times_ns"][~ours["image_pad"]], [t for t in times if t is not None]
    )


@pytest.mark.parametrize("fmt", ["parquet", "sqlite"])
@pytest.mark.parametrize(
    "spec",
    [
        {},
        {"history": 30, "target": 5, "stride": 3, "orientation": "five-d"},
        {"history": 7, "target": 1, "orientation": "roll-pitch"},
    ],
)
def test_every_field_equals_window_json(datasets, fmt, spec):
    path = datasets[fmt]
    ds = soccerdata.open(path)
    w = soccerdata.Windows(ds, images=False, **spec)
    dims = {"five-d": 5, "roll-pitch": 2}.get(spec.get("orientation"), 4)
    # The first (all padding but one step), one in the middle, the last.
    for k in (0, len(w) // 2, len(w) - 1):
        assert_same(w[k], json_window(path, ds, w, k, **spec), dims)
    assert "images" not in w[0]


def test_a_batch_is_its_windows_stacked(datasets):
    w = soccerdata.Windows(soccerdata.open(datasets["parquet"]), images=True, image_size=64)
    ks = [0, 5, len(w) // 3, len(w) - 1]
    b = w.batch(ks)
    for i, k in enumerate(ks):
        one = w[k]
        for field, value in one.items():
            np.testing.assert_array_equal(b[field][i], value, err_msg=field)
    assert b["images"].shape == (4, 10, 64, 64, 3) and b["images"].dtype == np.uint8
    # Padded frames are black (SoccerDiffusion's padding); the others are pictures.
    first = w[0]
    assert first["image_pad"].any()
    assert not first["images"][first["image_pad"]].any()
    shown = b["images"][3][~b["image_pad"][3]]
    assert len(shown) and all(f.std() > 1 for f in shown)
    # The arrays are the package's own and writable, as torch.from_numpy wants.
    assert b["joint_state"].flags.writeable and b["joint_state"].flags.c_contiguous


def test_both_formats_hand_out_the_same_windows(datasets):
    a = soccerdata.Windows(soccerdata.open(datasets["parquet"]), images=False)
    b = soccerdata.Windows(soccerdata.open(datasets["sqlite"]), images=False)
    assert len(a) == len(b)
    ks = list(range(0, len(a), 97))
    x, y = a.batch(ks), b.batch(ks)
    for field in x:
        np.testing.assert_array_equal(x[field], y[field], err_msg=field)


def test_soccerdiffusions_own_database_serves_windows(soccerdiffusion_db):
    ds = soccerdata.open(soccerdiffusion_db)
    assert ds.format == "sqlite"
    w = soccerdata.Windows(ds, images=True, history=20, target=5)
    assert len(w) > 0
    k = len(w) - 1
    assert_same(w[k], json_window(soccerdiffusion_db, ds, w, k, history=20, target=5), 4)
    assert (~w[k]["image_pad"]).any()


def test_stats_and_recordings_equal_the_cli(datasets):
    ds = soccerdata.open(datasets["parquet"])
    assert ds.stats() == cli_json("stats", datasets["parquet"])
    recs = ds.recordings
    assert [r["name"] for r in recs] == ["sample"] and len(ds) == 1
    assert recs[0]["ticks"] == round(recs[0]["duration_s"] * 50)
    assert recs[0]["frames"] > 0


def test_the_split_and_the_epoch_order_are_seeded_permutations(datasets):
    w = soccerdata.Windows(soccerdata.open(datasets["parquet"]), images=False)
    train, val = w.split(0.5, 0)
    assert sorted(train + val) == list(range(len(w)))  # one recording: all in train
    order = soccerdata.Windows.epoch_order(list(range(50)), seed=7, epoch=2)
    assert sorted(order) == list(range(50)) and order != list(range(50))
    assert order == soccerdata.Windows.epoch_order(list(range(50)), seed=7, epoch=2)
    assert order != soccerdata.Windows.epoch_order(list(range(50)), seed=7, epoch=3)
