"""Joint trajectories of two controllers after the same push, as an SVG: per joint, the
positions the robot reported (`robot_node.py --sent`) from a second before the push on, one
line per controller.

    python3 sim/trajectories.py OUT.svg DIR:LABEL DIR:LABEL [--episode K] [--joints A,B,...]

Each DIR is a `sim/evaluate.sh` output run with `ROBOT_ARGS="--sent DIR/sent.jsonl"`: its
`episodes.jsonl` gives the push's time, `sent.jsonl` the joint states. Same seed, same
episode: the same robot and the same push."""

import argparse
import json
import os

from world import JOINTS

COLOURS = ["#222222", "#e6750a", "#1f77b4"]
W, H = 430, 190  # one panel
LEFT, TOP, GAP = 52, 40, 34
BEFORE, AFTER = 1.0, 14.0  # s around the push


def load(directory, episode):
    with open(os.path.join(directory, "episodes.jsonl")) as f:
        ep = next(r for r in map(json.loads, f) if r["episode"] == episode)
    t0 = ep["push_at"]
    rows = []
    with open(os.path.join(directory, "sent.jsonl")) as f:
        for line in f:
            s = json.loads(line)
            if t0 - BEFORE <= s["t"] <= t0 + AFTER:
                rows.append((s["t"] - t0, s["position"]))
    return ep, rows


def ticks(lo, hi, n=5):
    step = (hi - lo) / n
    for nice in (0.1, 0.2, 0.25, 0.5, 1.0, 2.0):
        if nice >= step:
            step = nice
            break
    k = int(lo / step) - 1
    while k * step <= hi + 1e-9:
        if k * step >= lo - 1e-9:
            yield round(k * step, 3)
        k += 1


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("runs", nargs="+", help="DIR:LABEL")
    p.add_argument("--episode", type=int, default=0)
    p.add_argument("--joints", default="LShoulderPitch,LElbow,LHipPitch,LKnee,LAnklePitch,HeadTilt")
    a = p.parse_args()
    joints = a.joints.split(",")
    runs = []
    for spec in a.runs:
        directory, label = spec.rsplit(":", 1)
        ep, rows = load(directory, a.episode)
        runs.append((label, ep, rows))
    cols = 2
    nrows = (len(joints) + cols - 1) // cols
    width = LEFT + cols * (W + GAP + LEFT)
    height = TOP + nrows * (H + GAP + 20) + 10
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'font-family="DejaVu Sans, sans-serif" font-size="12">',
           f'<rect width="{width}" height="{height}" fill="white"/>']
    ep = runs[0][1]
    title = f"push {ep['direction']} ({ep['impulse']:.1f} N s), episode {a.episode}, seed {ep['seed']}: "
    title += "; ".join(f"{label} {e['outcome']}" + (f" at {e['recovery_s']:.1f} s" if e["recovery_s"] else "")
                       for label, e, _ in runs)
    out.append(f'<text x="{LEFT}" y="18" font-size="14">{title}</text>')
    x_at = lambda t: (t + BEFORE) / (BEFORE + AFTER) * W
    for n, joint in enumerate(joints):
        j = JOINTS.index(joint)
        ox = LEFT + (n % cols) * (W + GAP + LEFT)
        oy = TOP + (n // cols) * (H + GAP + 20)
        values = [r[1][j] for _, _, rows in runs for r in rows]
        lo, hi = min(values), max(values)
        pad = max(0.05, (hi - lo) * 0.08)
        lo, hi = lo - pad, hi + pad
        y_at = lambda v: H - (v - lo) / (hi - lo) * H
        out.append(f'<g transform="translate({ox},{oy})">')
        out.append(f'<text x="0" y="-6" font-weight="bold">{joint} [rad]</text>')
        out.append(f'<rect width="{W}" height="{H}" fill="none" stroke="#999"/>')
        for v in ticks(lo, hi):
            y = y_at(v)
            out.append(f'<line x1="0" x2="{W}" y1="{y:.1f}" y2="{y:.1f}" stroke="#eee"/>')
            out.append(f'<text x="-6" y="{y + 4:.1f}" text-anchor="end">{v:g}</text>')
        for t in range(0, int(AFTER) + 1, 2):
            x = x_at(t)
            out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{H}" y2="{H + 4}" stroke="#999"/>')
            out.append(f'<text x="{x:.1f}" y="{H + 16}" text-anchor="middle">{t} s</text>')
        out.append(f'<line x1="{x_at(0):.1f}" x2="{x_at(0):.1f}" y1="0" y2="{H}" stroke="#c00" '
                   'stroke-dasharray="4 3"/>')
        out.append(f'<text x="{x_at(0) + 3:.1f}" y="12" fill="#c00">push</text>')
        for k, (label, _, rows) in enumerate(runs):
            pts = " ".join(f"{x_at(t):.1f},{y_at(pos[j]):.1f}" for t, pos in rows[::2])
            out.append(f'<polyline points="{pts}" fill="none" stroke="{COLOURS[k % len(COLOURS)]}" '
                       'stroke-width="1.5"/>')
        out.append("</g>")
    lx = LEFT
    for k, (label, _, _) in enumerate(runs):
        out.append(f'<line x1="{lx}" x2="{lx + 24}" y1="{height - 12}" y2="{height - 12}" '
                   f'stroke="{COLOURS[k % len(COLOURS)]}" stroke-width="2"/>')
        out.append(f'<text x="{lx + 30}" y="{height - 8}">{label}</text>')
        lx += 40 + 8 * len(label) + 30
    out.append("</svg>")
    with open(a.out, "w") as f:
        f.write("\n".join(out))


if __name__ == "__main__":
    main()
