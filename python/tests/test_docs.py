"""The code blocks of docs/python.md run as written, in order, in one namespace."""

import re

import pytest

from conftest import REPO, SAMPLE

torch = pytest.importorskip("torch")


def test_the_python_page_runs(datasets, model, tmp_path):
    page = (REPO / "docs" / "python.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    assert len(blocks) == 3
    namespace = {
        "DATASET": datasets["parquet"],
        "SAMPLE_BAG": SAMPLE,
        "OUT_DIR": tmp_path,
        "MODEL": model,
    }
    torch.manual_seed(0)
    for code in blocks:
        exec(compile(code, "docs/python.md", "exec"), namespace)
    assert namespace["future"].shape == (10, 20)
    assert namespace["several"].shape == (4, 10, 20)
    assert [o["status"] for o in namespace["outcomes"]] == ["imported"]
    # The loop learned: its last loss is below that of predicting zeros for the same batch.
    last = namespace["b"]["target"]
    assert namespace["loss"].item() < 0.5 * (last**2).mean().item()
