"""transformers' Dinov2Model of facebook/dinov2-small's shape (ViT-S/14: 12 layers, 384
wide, 6 heads, the 37 x 37 position grid resized to 16 x 16 for 224 px) with random
weights, on random 224 x 224 frames, 2 threads: frames per second at batch 1 and 32,
the baseline of `embed --backbone dinov2-s14`'s frames/s. With WEIGHTS given, also
writes the random weights there (safetensors, Dinov2Model's names), for `embed` to run
the same shape. Run with the torch venv (scripts/venv.sh torch-venv
bench/torch-requirements.txt):
  target/tmp/torch-venv/bin/python3 bench/transformers_dinov2.py [WEIGHTS]
"""
import sys
import time

import torch
from transformers import Dinov2Config, Dinov2Model

torch.set_num_threads(2)
torch.manual_seed(0)
# Dinov2Config's defaults are ViT-B; these are facebook/dinov2-small's.
m = Dinov2Model(
    Dinov2Config(
        hidden_size=384, num_hidden_layers=12, num_attention_heads=6, intermediate_size=1536, image_size=518
    )
).eval()
if len(sys.argv) > 1:
    from safetensors.torch import save_file

    save_file({k: v.contiguous() for k, v in m.state_dict().items()}, sys.argv[1])
for batch in (1, 32):
    x = torch.randn(batch, 3, 224, 224)
    with torch.no_grad():
        m(pixel_values=x)
        start, frames = time.perf_counter(), 0
        while time.perf_counter() - start < 8:
            m(pixel_values=x)
            frames += batch
    seconds = time.perf_counter() - start
    print(f"transformers dinov2-small, batch {batch}: {frames / seconds:.1f} frames/s ({1000 * seconds / frames:.1f} ms a frame)")
