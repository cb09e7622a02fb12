"""Reads a soccerdata Parquet dataset with pyarrow alone and checks what its manifest
promises: row counts, tick range, per-joint means and game-state counts."""
import json
import math
import sys
from pathlib import Path

import pyarrow.parquet as pq

root = Path(sys.argv[1])
manifest = json.loads((root / "manifest.json").read_text())
fail = []
joints = manifest["joints"]
for rec in manifest["recordings"]:
    d = root / rec["path"]
    ticks = pq.read_table(d / "ticks.parquet")
    frames = pq.read_table(d / "frames.parquet", columns=["frame", "time_ns"])
    for name, table in [("ticks", ticks), ("frames", frames)]:
        if table.num_rows != rec["rows"][name]:
            fail.append(f"{rec['name']}: {name} has {table.num_rows} rows, manifest says {rec['rows'][name]}")
    t = ticks.column("time_ns").to_pylist()
    if t[0] != rec["stats"]["first_tick_ns"] or t[-1] != rec["stats"]["last_tick_ns"]:
        fail.append(f"{rec['name']}: tick range {t[0]}..{t[-1]} != manifest")
    if any(b - a != 20_000_000 for a, b in zip(t, t[1:])):
        fail.append(f"{rec['name']}: ticks are not 20 ms apart")
    for j, name in enumerate(joints):
        col = ticks.column(f"state_{name}").to_pylist()
        mean = sum(col) / len(col)
        if not math.isclose(mean, rec["stats"]["joint_state_mean"][j], rel_tol=1e-9, abs_tol=1e-12):
            fail.append(f"{rec['name']}: mean of state_{name} {mean} != {rec['stats']['joint_state_mean'][j]}")
    counts = {}
    for g in ticks.column("game_state").to_pylist():
        counts[g] = counts.get(g, 0) + 1
    if counts != rec["stats"]["game_state_ticks"]:
        fail.append(f"{rec['name']}: game states {counts} != {rec['stats']['game_state_ticks']}")
    if frames.column("frame").to_pylist() != list(range(frames.num_rows)):
        fail.append(f"{rec['name']}: frames are not numbered 0..n")
    # Every camera frame at its own time: strictly increasing, up to the last tick, and at
    # most one (the picture held at the origin) before the first.
    ft = frames.column("time_ns").to_pylist()
    if any(b <= a for a, b in zip(ft, ft[1:])):
        fail.append(f"{rec['name']}: frame times are not increasing")
    if ft and (ft[-1] > t[-1] or sum(1 for x in ft if x < t[0]) > 1):
        fail.append(f"{rec['name']}: frames {ft[0]}..{ft[-1]} outside the ticks {t[0]}..{t[-1]}")
if fail:
    print("\n".join(fail))
    sys.exit(1)
print(f"pyarrow check: ok ({len(manifest['recordings'])} recordings)")
