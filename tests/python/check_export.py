"""Decodes an MCAP exported by soccerdata with the independent mcap / mcap-ros2-support
readers (the ones that wrote the shared fixtures) and checks counts and the first values."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

path, expected = sys.argv[1], json.loads(sys.argv[2])
counts = {}
first = {}
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, ros in reader.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "/joint_states" and "/joint_states" not in first:
            first["/joint_states"] = list(ros.position)
fail = []
for topic, n in expected["counts"].items():
    if counts.get(topic, 0) != n:
        fail.append(f"{topic}: {counts.get(topic, 0)} messages, expected {n}")
if first.get("/joint_states") != expected["first_position"]:
    fail.append(f"first joint state {first.get('/joint_states')} != {expected['first_position']}")
if fail:
    print("\n".join(fail))
    sys.exit(1)
print("mcap_ros2 decoded", sum(counts.values()), "messages")
