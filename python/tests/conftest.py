"""Shared fixtures: the sample bag imported through the package into both formats, and the
CLI binary whose `window --json`, `sample --json` and `stats --json` are the oracles.

`SOCCERDATA_BIN` names the binary and `SOCCERDIFFUSION_DB` a database written by
SoccerDiffusion's importer (tests/python_package.rs sets both).
"""

import json
import os
import pathlib
import subprocess

import pytest

import soccerdata

REPO = pathlib.Path(__file__).resolve().parents[2]
SAMPLE = REPO / "fixtures" / "sample.mcap"


def cli(*args):
    """The CLI's stdout (it must succeed)."""
    binary = os.environ.get("SOCCERDATA_BIN") or str(REPO / "target" / "debug" / "soccerdata")
    done = subprocess.run(
        [binary, *map(str, args)], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, f"{args}: {done.stderr}"
    return done.stdout


def cli_json(*args):
    return json.loads(cli(*args, "--json"))


@pytest.fixture(scope="session")
def datasets(tmp_path_factory):
    """The sample imported by `soccerdata.import_bags`, as Parquet and as SQLite."""
    root = tmp_path_factory.mktemp("datasets")
    out = {}
    for fmt, name in [("parquet", "ds"), ("sqlite", "ds.sqlite")]:
        outcomes = soccerdata.import_bags([SAMPLE], profile="bit-bots", out=root / name, format=fmt)
        assert [o["status"] for o in outcomes] == ["imported"], outcomes
        out[fmt] = root / name
    return out


@pytest.fixture(scope="session")
def model(datasets, tmp_path_factory):
    """A tiny model trained a few steps by the CLI (any weights do for equivalence)."""
    path = tmp_path_factory.mktemp("model") / "tiny"
    cli("train", datasets["parquet"], "--config", "tiny", "--max-steps", "3", "-o", path)
    return path


@pytest.fixture(scope="session")
def soccerdiffusion_db():
    """SoccerDiffusion's own importer's database, where the shared fixtures are here."""
    default = REPO.parent / "shared/fixtures/soccerdiffusion/bitbots_raw_2s.sqlite3"
    db = pathlib.Path(os.environ.get("SOCCERDIFFUSION_DB") or default)
    if not db.exists():
        pytest.skip(f"{db} is not here")
    return db
