"""Publishes to the simulated robot's domain for tests/sim.rs, on Eclipse Cyclone DDS with the
simulation's own message declarations (sim/ros.py).

    sim_send.py command JOINT VALUE SECONDS   walkready with JOINT at VALUE (rad), 50 Hz
    sim_send.py latched READY_FILE            one latched /gamestate (READY), then waits for SIGTERM
"""

import os
import signal
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "sim"))

import ros  # noqa: E402
from world import JOINTS, walkready  # noqa: E402


def main():
    node = ros.Node(0)
    if sys.argv[1] == "command":
        joint, value, seconds = sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
        out = node.writer("/DynamixelController/command", ros.JointCommand)
        goals = walkready() | {joint: value}
        n = len(JOINTS)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out.write(ros.JointCommand(header=ros.header(time.time_ns()), joint_names=list(JOINTS),
                                       positions=[goals[j] for j in JOINTS], velocities=[-1.0] * n,
                                       accelerations=[-1.0] * n, max_currents=[-1.0] * n))
            time.sleep(0.02)
    elif sys.argv[1] == "latched":
        stop = []
        signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
        signal.signal(signal.SIGINT, lambda *_: stop.append(1))
        out = node.writer("/gamestate", ros.GameState, ros.LATCHED)
        out.write(ros.GameState(header=ros.header(time.time_ns()), game_state=1))
        open(sys.argv[2], "w").close()
        while not stop:
            time.sleep(0.05)
    else:
        sys.exit(f"unknown mode {sys.argv[1]}")


if __name__ == "__main__":
    main()
