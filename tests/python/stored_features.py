"""What the embedding oracles share (check_embedding.py, check_dinov2.py): the frames
soccerdata resized, ImageNet-normalised, and the comparison of the features an SQLite
dataset stores with the oracle's, read with Python's sqlite3 as float32s."""
import sqlite3

import numpy as np
import torch


def frames(path, count):
    """FRAMES.u8 (count x 224 x 224 RGB, row-major) as normalised NCHW float32s."""
    px = np.fromfile(path, dtype=np.uint8).reshape(count, 224, 224, 3)
    x = torch.from_numpy(px.astype(np.float32) / 255.0).permute(0, 3, 1, 2)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    return (x - mean) / std


def compare(db, ids, want, backbone):
    """Each Image.embedding of `ids` equals the row of `want` (to 1e-4 of its largest
    value), and every recording's record names `backbone` and the width."""
    dims = want.shape[1]
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    worst = 0.0
    for i, image_id in enumerate(ids):
        (blob,) = con.execute('SELECT embedding FROM "Image" WHERE _id = ?', (image_id,)).fetchone()
        got = np.frombuffer(blob, dtype="<f4")
        assert got.shape == (dims,), got.shape
        scale = max(1.0, float(np.abs(want[i]).max()))
        worst = max(worst, float(np.abs(got - want[i]).max()) / scale)
    record = con.execute("SELECT backbone, dims FROM soccerdata_embedding").fetchall()
    assert record and all(r == (backbone, dims) for r in record), record
    print(f"{len(ids)} frames, worst difference {worst:.2e} of the largest feature")
    assert worst < 1e-4, worst
