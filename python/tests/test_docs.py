"""The code blocks of docs/python.md run as written, in order, in one namespace."""

import re

from conftest import REPO, SAMPLE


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
    for code in blocks:
        exec(compile(code, "docs/python.md", "exec"), namespace)
    assert namespace["future"].shape == (10, 20)
    assert namespace["several"].shape == (4, 10, 20)
    assert [o["status"] for o in namespace["outcomes"]] == ["imported"]
    assert namespace["loss"].item() < 1.0
