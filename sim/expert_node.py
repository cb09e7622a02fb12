"""The expert as a ROS 2 node: reads `/imu/data`, publishes `/DynamixelController/command`
(bitbots_msgs/JointCommand, all 20 joints) at 50 Hz, exactly as `soccerdata drive` would, so
that the two are interchangeable in front of the simulated robot.

    python3 sim/expert_node.py [--domain-id N] [--events FILE] [--open-loop DEMOS [--once]]

Its clock is the IMU's stamps, so it keeps time with the simulation at any speed. Each fall
seen, animation started and stand-up finished goes to `--events` as a JSON line.

`--open-loop DEMOS` swaps the behaviour for the open-loop baseline: the fall detected as the
expert detects it, then the average of the recoveries recorded in DEMOS (`demos.sh`) for
that direction played blind (`behaviour.OpenLoop`); with `--once`, no second playback
until the robot has stood upright again.
"""

import argparse
import json
import signal

import ros
from behaviour import Expert, OpenLoop
from world import JOINTS

PERIOD_NS = 20_000_000  # 50 Hz


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain-id", type=int, default=0)
    p.add_argument("--events", default=None, help="what the behaviour did, one JSON line each")
    p.add_argument("--ready", default=None, help="a file created once the node's topics exist")
    p.add_argument("--open-loop", default=None, metavar="DEMOS",
                   help="play the average recovery recorded in DEMOS instead of the expert")
    p.add_argument("--once", action="store_true",
                   help="with --open-loop: look for a fall again only once the robot stood upright")
    a = p.parse_args()
    if a.open_loop:
        from recoveries import average
        tracks, counts = average(a.open_loop)
        print(json.dumps({"open_loop_recoveries": counts}), flush=True)
        expert = OpenLoop(tracks, once=a.once)
    else:
        expert = Expert()
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))

    node = ros.Node(a.domain_id)
    imu = node.reader("/imu/data", ros.Imu, ros.Qos(ros.Policy.Reliability.BestEffort,
                                                      ros.Policy.History.KeepLast(10)))
    out = node.writer("/DynamixelController/command", ros.JointCommand)
    if a.ready:
        open(a.ready, "w").close()
    events = open(a.events, "a") if a.events else None
    seen_events = 0
    next_ns = None
    waitset = ros.WaitSet(node.dp)
    waitset.attach(ros.ReadCondition(imu, ros.SampleState.Any | ros.ViewState.Any | ros.InstanceState.Any))
    while not stop:
        waitset.wait(ros.duration(milliseconds=100))
        for s in imu.take(N=10):
            if not isinstance(s, ros.Imu):
                continue
            ns = ros.stamp_ns(s.header)
            o, w = s.orientation, s.angular_velocity
            goals = expert.tick(ns / 1e9, (o.x, o.y, o.z, o.w), (w.x, w.y, w.z))
            if next_ns is None or ns >= next_ns:
                # On the 20 ms grid of the first stamp; a late message skips ticks, never bunches.
                next_ns = ns + PERIOD_NS if next_ns is None else next_ns + PERIOD_NS * (1 + (ns - next_ns) // PERIOD_NS)
                n = len(JOINTS)
                out.write(ros.JointCommand(header=ros.header(ns), joint_names=list(JOINTS), positions=goals,
                                           velocities=[-1.0] * n, accelerations=[-1.0] * n,
                                           max_currents=[-1.0] * n))
            for t, what in expert.events[seen_events:]:
                if events:
                    events.write(json.dumps({"t": t, "event": what}) + "\n")
                    events.flush()
            seen_events = len(expert.events)


if __name__ == "__main__":
    main()
