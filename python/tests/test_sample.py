"""`soccerdata.sample` equals `soccerdata sample --json` for the same model and window."""

import numpy as np
import pytest

import soccerdata
from conftest import cli_json


def test_sample_equals_the_cli(datasets, model):
    ds = soccerdata.open(datasets["parquet"])
    m = soccerdata.Model(model)
    assert m.config["model"]["target"] == 10 and not m.distilled
    w = m.windows(ds)
    for tick in (0, 250):
        theirs = cli_json("sample", model, datasets["parquet"], "--recording", "sample", "--index", tick)
        assert w.position(tick) == (0, tick)
        ours = soccerdata.sample(m, w[tick])
        assert ours.shape == (10, 20) and ours.dtype == np.float32
        np.testing.assert_allclose(ours, np.array(theirs["trajectory"], dtype=np.float32), atol=1e-6)
    # A model directory works as well as a loaded model.
    np.testing.assert_array_equal(soccerdata.sample(model, w[250]), soccerdata.sample(m, w[250]))


def test_batches_and_several_samples(datasets, model):
    m = soccerdata.Model(model)
    w = m.windows(soccerdata.open(datasets["parquet"]))
    b = w.batch([0, 100, 200])
    out = soccerdata.sample(m, b)
    assert out.shape == (3, 10, 20)
    # The noise is drawn for the batch in order: the first window's is the single window's.
    np.testing.assert_allclose(out[0], soccerdata.sample(m, w[0]), atol=1e-5)
    assert not np.allclose(out[1], out[2])
    many = soccerdata.sample(m, w[100], samples=4, seed=1)
    assert many.shape == (4, 10, 20)
    assert not np.allclose(many[0], many[1])


def test_a_window_of_another_shape_is_refused_by_name(datasets, model):
    m = soccerdata.Model(model)
    other = soccerdata.Windows(soccerdata.open(datasets["parquet"]), history=7, images=False)
    with pytest.raises(ValueError, match="joint_state"):
        soccerdata.sample(m, other[0])
    good = m.windows(soccerdata.open(datasets["parquet"]))[0]
    del good["pad"]
    with pytest.raises(ValueError, match="pad"):
        soccerdata.sample(m, good)
    good = m.windows(soccerdata.open(datasets["parquet"]))[0]
    good["game_state"] = 9
    with pytest.raises(ValueError, match="game_state"):
        soccerdata.sample(m, good)
