"""Windows per second from Python (the `soccerdata` package), beside SoccerDiffusion's own
loader: 30 windows/s with ten 224 px frames, 136 without, on this machine kind (issue 21).

    python bench/python_windows.py DATASET [--windows N] [--batch 64] [--json]

Runs, on the same random windows: `Windows.batch` directly; the torch adapter through
`soccerdata.torch.loader` with 0 and 2 workers (each worker builds whole batches); and
torch's plain `DataLoader(WindowDataset(...), batch_size=B)` (its batched fetch). With
frames, "cold" is the first pass (every frame decoded), "warm" a second one (the
decoded-frame cache; the 2-worker loaders keep their workers, so each keeps its cache).
Needs numpy, torch and an installed `soccerdata` (`pip install ./python`).
"""

import argparse
import json
import random
import sys
import time

import soccerdata

SOCCERDIFFUSION = {False: 136.0, True: 30.0}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset")
    p.add_argument("--windows", type=int, default=4096, help="windows per run (without frames)")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    import torch
    from soccerdata.torch import WindowDataset, loader

    torch.set_num_threads(2)
    rows = []

    def timed(name, images, passes, batches):
        """Each pass over `batches()` (an iterable of batch dicts) as one row."""
        for which in passes:
            t = time.perf_counter()
            n = sum(len(b["tick"]) for b in batches())
            rate = n / (time.perf_counter() - t)
            rows.append(
                {
                    "run": f"{name}, {which}",
                    "images": images,
                    "windows": n,
                    "windows_per_s": rate,
                    "vs_soccerdiffusion": rate / SOCCERDIFFUSION[images],
                }
            )

    for images in (False, True):
        spec = {"images": images}
        w = soccerdata.Windows(soccerdata.open(a.dataset), **spec)
        n = min(a.windows if not images else a.windows // 4, len(w))
        rng = random.Random(11)
        picks = [rng.randrange(len(w)) for _ in range(n)]
        chunks = [picks[i : i + a.batch] for i in range(0, n, a.batch)]
        label = "10 frames of 224 px" if images else "no frames"
        passes = ["cold", "warm"] if images else ["warm"]
        timed(f"Windows.batch({a.batch}), {label}", images, passes, lambda: (w.batch(c) for c in chunks))
        data = WindowDataset(a.dataset, **spec)
        for workers in (0, 2):
            extra = {"persistent_workers": True} if workers else {}
            dl = loader(data, picks, batch_size=a.batch, num_workers=workers, **extra)
            timed(f"soccerdata.torch.loader, {workers} workers, {label}", images, passes, lambda: dl)
            del dl
        plain = torch.utils.data.DataLoader(
            torch.utils.data.Subset(data, picks), batch_size=a.batch, num_workers=2,
            persistent_workers=True,
        )
        timed(f"DataLoader(batch_size={a.batch}), 2 workers, {label}", images, passes, lambda: plain)
        del plain
    if a.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
        return
    print(f"{a.dataset}: {len(w)} windows; SoccerDiffusion's loader: 136 windows/s without frames, 30 with")
    print(f"| run | windows/s | x SoccerDiffusion |\n|---|---|---|")
    for r in rows:
        print(f"| {r['run']} | {r['windows_per_s']:,.0f} | {r['vs_soccerdiffusion']:,.0f} |")


if __name__ == "__main__":
    main()
