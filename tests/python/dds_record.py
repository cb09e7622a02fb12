"""Records ROS 2 topics with Eclipse Cyclone DDS (an implementation independent of ours),
under ROS 2's middleware names: topic `rt/<name>`, type `<pkg>::msg::dds_::<Type>_`, the
message types declared as ROS 2's IDL maps them (final structs, XCDR1) in `sim/ros.py`.

    dds_record.py OUT.json READY_FILE COMMAND_TOPIC

records COMMAND_TOPIC (bitbots_msgs/JointCommand), `/joint_states` (arrival times only) and
`/diagnostics` until SIGINT or SIGTERM, then writes every sample with its arrival time.
READY_FILE is created once the readers exist.
"""

import json
import os
import signal
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Qos, Policy, ReadCondition, ViewState, InstanceState, SampleState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.internal import InvalidSample
from cyclonedds.idl.types import sequence, uint8
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

# The ROS 2 message types the simulated robot speaks (Cyclone's IDL, not our code).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sim"))
from ros import Header, JointCommand, JointState, stamp_ns  # noqa: E402


@dataclass
@final
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
@final
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
@final
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


def main():
    out_path, ready_path, command_topic = sys.argv[1:4]
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    dp = DomainParticipant(0)
    qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(1000))
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000))
    # Joint states first: of samples taken in one pass, theirs are stamped first.
    readers = {
        "joint_states": DataReader(dp, Topic(dp, "rt/joint_states", JointState), qos=sensor),
        "command": DataReader(dp, Topic(dp, "rt" + command_topic, JointCommand), qos=qos),
        "diagnostics": DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=qos),
    }
    ws = WaitSet(dp)
    for r in readers.values():
        ws.attach(ReadCondition(r, ViewState.Any | InstanceState.Any | SampleState.Any))
    rec = {"command": [], "joint_states": [], "diagnostics": []}
    open(ready_path, "w").close()
    while not stop:
        ws.wait(duration(milliseconds=50))
        for kind, r in readers.items():
            for s in r.take(N=1000):
                t = time.time_ns()
                if isinstance(s, InvalidSample):
                    # A state change (a writer gone), not a message.
                    continue
                if kind == "command":
                    rec[kind].append(
                        {"arrival_ns": t, "stamp_ns": stamp_ns(s.header), "names": list(s.joint_names),
                         "positions": list(s.positions), "velocities": list(s.velocities)}
                    )
                elif kind == "joint_states":
                    rec[kind].append({"arrival_ns": t})
                else:
                    rec[kind].append(
                        {"arrival_ns": t, "level": s.status[0].level, "message": s.status[0].message,
                         "values": {kv.key: kv.value for kv in s.status[0].values}}
                    )
    with open(out_path, "w") as f:
        json.dump(rec, f)


if __name__ == "__main__":
    main()
