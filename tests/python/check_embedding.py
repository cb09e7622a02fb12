"""torchvision's ResNet-18 as the oracle of `soccerdata embed` (run by the torch venv).

  check_embedding.py weights OUT.safetensors [SEED]
      writes a randomly initialised torchvision ResNet-18 (batch norm statistics and
      affine terms random too, so that folding them is checked) as its state dict.
  check_embedding.py check WEIGHTS DB FRAMES.u8 FRAME_IDS_JSON
      FRAMES.u8 holds the frames soccerdata resized to 224 x 224 (RGB, row-major), the
      Image._ids in FRAME_IDS_JSON say whose; each Image.embedding, read with Python's
      sqlite3 as float32s, must equal torchvision's 512-d pooled features of the frame,
      normalised with ImageNet's mean and std.
"""
import json
import sqlite3
import sys

import numpy as np
import torch
import torchvision
from safetensors.torch import load_file, save_file


def model():
    m = torchvision.models.resnet18(weights=None)
    m.fc = torch.nn.Identity()
    return m.eval()


if sys.argv[1] == "weights":
    torch.manual_seed(int(sys.argv[3]) if len(sys.argv) > 3 else 7)
    m = torchvision.models.resnet18(weights=None)
    with torch.no_grad():
        for bn in m.modules():
            if isinstance(bn, torch.nn.BatchNorm2d):
                bn.running_mean.normal_(0.0, 0.2)
                bn.running_var.uniform_(0.5, 2.0)
                bn.weight.uniform_(0.5, 1.5)
                bn.bias.normal_(0.0, 0.2)
    save_file({k: v.contiguous() for k, v in m.state_dict().items()}, sys.argv[2])
    sys.exit(0)

weights, db, frames_path, ids = sys.argv[2], sys.argv[3], sys.argv[4], json.loads(sys.argv[5])
m = model()
state = {k: v for k, v in load_file(weights).items() if not k.startswith("fc.")}
m.load_state_dict(state, strict=True)
px = np.fromfile(frames_path, dtype=np.uint8).reshape(len(ids), 224, 224, 3)
x = torch.from_numpy(px.astype(np.float32) / 255.0).permute(0, 3, 1, 2)
mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
with torch.no_grad():
    want = m((x - mean) / std).numpy()
con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
worst = 0.0
for i, image_id in enumerate(ids):
    (blob,) = con.execute('SELECT embedding FROM "Image" WHERE _id = ?', (image_id,)).fetchone()
    got = np.frombuffer(blob, dtype="<f4")
    assert got.shape == (512,), got.shape
    scale = max(1.0, float(np.abs(want[i]).max()))
    worst = max(worst, float(np.abs(got - want[i]).max()) / scale)
record = con.execute("SELECT backbone, dims FROM soccerdata_embedding").fetchall()
assert record and all(r == ("resnet18", 512) for r in record), record
print(f"{len(ids)} frames, worst difference {worst:.2e} of the largest feature")
assert worst < 1e-4, worst
