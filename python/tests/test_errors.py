"""Bad input raises a Python exception with the library's message, never a crash."""

import os

import numpy as np
import pytest

import soccerdata
from conftest import SAMPLE


def test_a_bad_path_raises_with_the_path(tmp_path):
    with pytest.raises(soccerdata.SoccerdataError, match="no-such-dataset"):
        soccerdata.open(tmp_path / "no-such-dataset")
    with pytest.raises(soccerdata.SoccerdataError, match="missing.mcap"):
        soccerdata.import_bags([tmp_path / "missing.mcap"], profile="bit-bots", out=tmp_path / "ds")
    # Without strict, the failure is in the outcome.
    out = soccerdata.import_bags(
        [tmp_path / "missing.mcap"], profile="bit-bots", out=tmp_path / "ds2", strict=False
    )
    assert out[0]["status"] == "failed" and "missing.mcap" in out[0]["reason"]
    with pytest.raises(soccerdata.SoccerdataError, match="no-such-model"):
        soccerdata.Model(tmp_path / "no-such-model")


def test_a_bag_that_is_not_one_raises(tmp_path):
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(SAMPLE.read_bytes()[:5000])
    with pytest.raises(soccerdata.SoccerdataError, match="garbage.mcap"):
        soccerdata.import_bags([bad], profile="bit-bots", out=tmp_path / "ds")
    with pytest.raises(soccerdata.SoccerdataError, match="no-such-profile"):
        soccerdata.import_bags([SAMPLE], profile="no-such-profile", out=tmp_path / "ds")


def test_bad_arguments_and_indices(datasets):
    ds = soccerdata.open(datasets["parquet"])
    with pytest.raises(ValueError, match="orientation"):
        soccerdata.Windows(ds, orientation="euler")
    with pytest.raises(ValueError, match="features"):
        soccerdata.Windows(ds, images="pixels")
    with pytest.raises(soccerdata.SoccerdataError, match="positive"):
        soccerdata.Windows(ds, history=0)
    with pytest.raises(soccerdata.SoccerdataError, match="embed"):
        soccerdata.Windows(ds, images="features")
    with pytest.raises(soccerdata.SoccerdataError, match="filter"):
        soccerdata.Windows(ds, skip_still=True)
    w = soccerdata.Windows(ds, images=False)
    with pytest.raises(IndexError):
        w[len(w)]
    with pytest.raises(IndexError):
        w.batch([0, len(w)])
    np.testing.assert_array_equal(w[-1]["joint_state"], w[len(w) - 1]["joint_state"])


def test_a_handle_from_the_parent_process_refuses_in_a_forked_child(datasets):
    w = soccerdata.Windows(soccerdata.open(datasets["sqlite"]), images=False)
    w.batch([0, 1])  # the parent's pool and connection are in use
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report what happened and leave without cleanup
        try:
            w[0]
            message = b"served"
        except RuntimeError as e:
            message = str(e).encode()
        os.write(write, message)
        os._exit(0)
    os.close(write)
    message = os.read(read, 4096).decode()
    os.waitpid(pid, 0)
    assert "open one in each process" in message, message
    assert w[3]["tick"] == 3  # the parent's handle still serves
