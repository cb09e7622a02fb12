"""Decodes an MCAP exported by soccerdata with the independent mcap / mcap-ros2-support
readers (the ones that wrote the shared fixtures) and checks counts and the first values.
With a third argument, the viewer layout written beside it: every panel placed in the
layout tree, and every message path it plots resolving in the decoded messages."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

path, expected = sys.argv[1], json.loads(sys.argv[2])
counts = {}
first = {}
samples = {}
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, ros in reader.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        samples.setdefault(channel.topic, ros)
        if channel.topic == "/joint_states" and "/joint_states" not in first:
            first["/joint_states"] = list(ros.position)
fail = []
for topic, n in expected["counts"].items():
    if counts.get(topic, 0) != n:
        fail.append(f"{topic}: {counts.get(topic, 0)} messages, expected {n}")
if first.get("/joint_states") != expected["first_position"]:
    fail.append(f"first joint state {first.get('/joint_states')} != {expected['first_position']}")


def resolve(message, path):
    """A Foxglove message path's field part (`position[3]`, `orientation.x`) on a message."""
    value = message
    for part in path.split("."):
        name, _, index = part.partition("[")
        value = getattr(value, name)
        if index:
            value = value[int(index.rstrip("]"))]
    return float(value)


if len(sys.argv) > 3:
    with open(sys.argv[3]) as f:
        layout = json.load(f)
    placed = []

    def walk(node):
        if isinstance(node, str):
            placed.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    if sorted(placed) != sorted(layout["configById"]):
        fail.append(f"layout places {sorted(placed)}, configures {sorted(layout['configById'])}")
    resolved = 0
    for panel, config in layout["configById"].items():
        image = config.get("imageMode", {}).get("imageTopic")
        if image is not None and image not in counts:
            fail.append(f"{panel}: image topic {image} not in the file")
        for p in config.get("paths", []):
            topic, _, field = p["value"].partition(".")
            try:
                resolve(samples[topic], field)
                resolved += 1
            except (KeyError, AttributeError, IndexError, TypeError, ValueError) as e:
                fail.append(f"{panel}: {p['value']} does not resolve: {e!r}")
    print("layout:", len(placed), "panels,", resolved, "message paths resolved")
if fail:
    print("\n".join(fail))
    sys.exit(1)
print("mcap_ros2 decoded", sum(counts.values()), "messages")
