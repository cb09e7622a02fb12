"""The average recorded recovery per fall direction, from a demonstration set (`demos.sh`): for
each fall the expert detected, the joint commands it published from that instant on, on a
20 ms grid, averaged over the falls in that direction. The open-loop baseline plays these
without looking at the robot again (`behaviour.OpenLoop`)."""

import glob
import json
import os

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from world import JOINTS

PERIOD = 0.02  # s
LENGTH = 14.0  # s from the detection: past the longest stand-up and walkready


def _commands(bag):
    """(stamps s, goals [n, 20]) of the bag's joint commands, in stamp order."""
    stamps, goals = [], []
    index = {j: i for i, j in enumerate(JOINTS)}
    with open(bag, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/DynamixelController/command"]):
            row = np.full(len(JOINTS), np.nan)
            for name, value in zip(msg.joint_names, msg.positions):
                if name in index:
                    row[index[name]] = value
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            goals.append(row)
    order = np.argsort(stamps)
    return np.array(stamps)[order], np.array(goals)[order]


def average(demos):
    """{direction: [ticks, 20]} from DEMOS/demo-*.mcap and the expert's events beside them."""
    runs = {}
    grid = np.arange(0.0, LENGTH, PERIOD)
    for bag in sorted(glob.glob(os.path.join(demos, "demo-*.mcap"))):
        events = bag[: -len(".mcap")] + ".events.jsonl"
        stamps, goals = _commands(bag)
        with open(events) as f:
            falls = [json.loads(line) for line in f]
        for e in falls:
            if not e["event"].startswith("fall "):
                continue
            # Past the bag's end (the session's last push), its last command: walkready held.
            at = np.searchsorted(stamps, e["t"] + grid, side="right") - 1
            if at[0] < 0:
                continue
            runs.setdefault(e["event"][len("fall "):], []).append(goals[at])
    if not runs:
        raise SystemExit(f"{demos}: no recorded falls (demo-*.mcap with demo-*.events.jsonl)")
    return {d: np.mean(r, axis=0) for d, r in runs.items()}, {d: len(r) for d, r in runs.items()}
