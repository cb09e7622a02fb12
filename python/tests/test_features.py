"""`images="features"`: the vectors `soccerdata embed` stored, equal to `window --features`."""

import numpy as np
import pytest

import soccerdata
from conftest import SAMPLE, cli, cli_json

torch = pytest.importorskip("torch")
torchvision = pytest.importorskip("torchvision")
safetensors_torch = pytest.importorskip("safetensors.torch")


@pytest.mark.parametrize("fmt", ["parquet", "sqlite"])
def test_stored_features_equal_window_json(tmp_path, fmt):
    out = tmp_path / ("ds" if fmt == "parquet" else "ds.sqlite")
    soccerdata.import_bags([SAMPLE], profile="bit-bots", out=out, format=fmt)
    torch.manual_seed(3)
    weights = tmp_path / "resnet18.safetensors"
    state = torchvision.models.resnet18(weights=None).state_dict()
    safetensors_torch.save_file({k: v.contiguous() for k, v in state.items()}, str(weights))
    cli("embed", out, "--backbone", "resnet18", "--weights", weights)
    w = soccerdata.Windows(soccerdata.open(out), images="features", history=20)
    assert w.feature_dims == 512
    for k in (0, len(w) // 2, len(w) - 1):
        x = w[k]
        assert "images" not in x and x["features"].shape == (10, 512)
        theirs = cli_json("window", out, "--recording", "sample", "--index", x["tick"], "--history", 20, "--features")
        np.testing.assert_array_equal(x["features"], np.array(theirs["features"], dtype=np.float32))
        assert not x["features"][x["image_pad"]].any()
        assert k == 0 or x["features"][~x["image_pad"]].any()
