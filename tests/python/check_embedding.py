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
import sys

import torch
import torchvision
from safetensors.torch import load_file, save_file
from stored_features import compare, frames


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
with torch.no_grad():
    want = m(frames(frames_path, len(ids))).numpy()
compare(db, ids, want, "resnet18")
