"""`transformers`' Dinov2Model as the oracle of `soccerdata embed --backbone dinov2-s14`
(run by the torch venv).

  check_dinov2.py weights OUT.safetensors [SEED]
      writes a randomly initialised Dinov2Model of ViT-S/14's width (384, 6 heads) with
      two layers and the 37 x 37 position grid of `facebook/dinov2-small` (518 px), so
      224 px frames take the bicubic resize of the grid to 16 x 16. The layer scales,
      norms, CLS token and position embeddings are drawn at random too (their
      initial values are ones and near-zeros, which would hide mistakes).
  check_dinov2.py check WEIGHTS DB FRAMES.u8 FRAME_IDS_JSON
      FRAMES.u8 holds the frames soccerdata resized to 224 x 224 (RGB, row-major), the
      Image._ids in FRAME_IDS_JSON say whose; each Image.embedding, read with Python's
      sqlite3 as float32s, must equal the model's CLS token after its final layer norm
      (`pooler_output`) for the frame normalised with ImageNet's mean and std.
"""
import json
import sys

import torch
from safetensors.torch import load_file, save_file
from stored_features import compare, frames
from transformers import Dinov2Config, Dinov2Model

CONFIG = Dinov2Config(
    hidden_size=384,
    num_hidden_layers=2,
    num_attention_heads=6,
    intermediate_size=1536,
    image_size=518,
    patch_size=14,
)

if sys.argv[1] == "weights":
    torch.manual_seed(int(sys.argv[3]) if len(sys.argv) > 3 else 11)
    m = Dinov2Model(CONFIG).eval()
    with torch.no_grad():
        for name, p in m.named_parameters():
            if "lambda1" in name or name.endswith("norm1.weight") or name.endswith("norm2.weight") or name == "layernorm.weight":
                p.uniform_(0.5, 1.5)
            elif name.endswith(".bias") or name in ("embeddings.cls_token", "embeddings.position_embeddings"):
                p.normal_(0.0, 0.2)
    save_file({k: v.contiguous() for k, v in m.state_dict().items()}, sys.argv[2])
    sys.exit(0)

weights, db, frames_path, ids = sys.argv[2], sys.argv[3], sys.argv[4], json.loads(sys.argv[5])
m = Dinov2Model(CONFIG).eval()
m.load_state_dict(load_file(weights), strict=True)
with torch.no_grad():
    out = m(pixel_values=frames(frames_path, len(ids)))
assert torch.equal(out.pooler_output, out.last_hidden_state[:, 0])
compare(db, ids, out.pooler_output.numpy(), "dinov2-s14")
