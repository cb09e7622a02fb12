"""Reads a bag that `soccerdata record` wrote with the `mcap` and `mcap-ros2-support`
readers (independent of ours) and holds it against what the simulated robot says it sent.

    check_record.py BAG SENT.jsonl

Every /joint_states message the robot sent while the recorder ran is in the bag once, in
order, with its values; the latched /gamestate sent before the recorder joined is there.
"""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main():
    bag, sent_path = sys.argv[1:3]
    sent = {}
    for line in open(sent_path):
        s = json.loads(line)
        sent[s["stamp_ns"]] = s
    got = []
    games = []
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if channel.topic == "/joint_states":
                h = msg.header.stamp
                got.append((h.sec * 1_000_000_000 + h.nanosec, list(msg.name), list(msg.position)))
            elif channel.topic == "/gamestate":
                games.append(msg.game_state)
    assert "transient_local" in channels["/gamestate"].metadata["offered_qos_profiles"], channels["/gamestate"].metadata
    assert 1 in games, f"the latched READY is missing: {games[:5]}"
    assert 3 in games, f"the robot's PLAYING is missing: {games[:5]}"
    assert len(got) > 100, len(got)
    stamps = [g[0] for g in got]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), "out of order or twice"
    for stamp, names, positions in got:
        s = sent.get(stamp)
        assert s is not None, f"a joint state stamped {stamp} the robot never sent"
        assert len(names) == 20 and positions == s["position"], (stamp, positions, s["position"])
    # None lost in between: every message sent from the first recorded to the last.
    between = [t for t in sent if stamps[0] <= t <= stamps[-1]]
    assert len(between) == len(got), f"{len(between)} sent, {len(got)} recorded"
    print(json.dumps({"joint_states": len(got), "gamestates": len(games)}))


if __name__ == "__main__":
    main()
