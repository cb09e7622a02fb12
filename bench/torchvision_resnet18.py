"""torchvision's ResNet-18 (fc left out: the 512 pooled features `soccerdata embed` stores)
on random 224 x 224 frames, 2 threads: frames per second at batch 1 and 32, the baseline
of `embed`'s frames/s. Run with the torch venv (scripts/venv.sh torch-venv
bench/torch-requirements.txt):  target/tmp/torch-venv/bin/python3 bench/torchvision_resnet18.py
"""
import time

import torch
import torchvision

torch.set_num_threads(2)
m = torchvision.models.resnet18(weights=None)
m.fc = torch.nn.Identity()
m.eval()
for batch in (1, 32):
    x = torch.randn(batch, 3, 224, 224)
    with torch.no_grad():
        m(x)
        start, frames = time.perf_counter(), 0
        while time.perf_counter() - start < 8:
            m(x)
            frames += batch
    seconds = time.perf_counter() - start
    print(f"torchvision resnet18, batch {batch}: {frames / seconds:.1f} frames/s ({1000 * seconds / frames:.1f} ms a frame)")
