"""The simulated Wolfgang-OP as a ROS 2 node: what the real robot publishes, on the `bit-bots`
profile's topics and types, and its servos driven by `/DynamixelController/command`.

    python3 sim/robot_node.py [--push front,back,left,right --tries N] [--seed S] [--randomise]
                              [--speed X] [--clock] [--duration S] [--log FILE] [--json]

Publishes `/joint_states` (sensor_msgs/JointState: all 20 joints' positions, velocities and
efforts) and `/imu/data` (sensor_msgs/Imu: orientation, rates and acceleration, with noise)
every 10 ms, `/gamestate` (PLAYING, latched) once a second, and with `--clock` the simulation's
time on `/clock`, every message stamped with it. Real time by default; `--speed` scales it
(with `--clock`; 0: as fast as the CPU steps).

With `--push`, it runs episodes: the robot placed standing (a handler holds its servos in
walkready for the first second), pushed once at a random moment with a seeded strength, then
judged from the simulation's ground truth, never from what the controller says: it recovered
when, within `--time-limit` s of the push, its torso stood upright (within 20 degrees, at
walking height, both feet on the floor) for 2 s; a try that rose and fell again counts as a
retry. `--push-again` pushes once more, the same way, as the robot comes up (0.3 s after it
first rises): what a recovery that looks at the robot survives and a blind one does not.
One JSON line per episode goes to `--log`; the table per direction to stdout.
"""

import argparse
import json
import math
import os
import signal
import sys
import time

# Before MuJoCo is loaded: offscreen rendering (--filmstrip) with no display through EGL;
# without it no GL at all, so a machine with no GL libraries runs the node.
os.environ.setdefault("MUJOCO_GL", "egl" if "--filmstrip" in sys.argv else "disable")

import numpy as np

import ros
from world import DIRECTIONS, JOINTS, Randomisation, World, walkready

PERIOD = 0.01  # s between sensor messages
STEPS = 5  # physics steps of 2 ms per period
HOLD = 1.0  # s the handler holds a newly placed robot
UPRIGHT = math.cos(math.radians(20))
STAND_HEIGHT = 0.28  # m: the torso at walking height (walkready: 0.36, a squat: 0.20)
STAND_FOR = 2.0  # s
DETECT = 0.5  # rad: a commanded joint this far from the standing command: a recovery started

# Push strengths (N s at the shoulders over 0.1 s) that topple the nominal robot in each
# direction with a margin: it falls backwards most easily (docs/sim.md).
IMPULSE = {"front": (4.5, 7.0), "back": (2.0, 4.0), "left": (4.5, 7.0), "right": (5.0, 7.0)}


class Judge:
    """One episode's verdict from ground truth."""

    def __init__(self, direction, push_at, limit):
        self.direction, self.push_at, self.limit = direction, push_at, limit
        self.fell = False
        self.risen = False
        self.retries = 0
        self.stand_since = None
        self.detected = False
        self.recovered_at = None
        self.reference = None  # the command in force at the push

    def see(self, world, now, goal):
        if now < self.push_at:
            return None
        if self.reference is None:
            self.reference = goal.copy()
        if np.max(np.abs(goal - self.reference)) > DETECT:
            self.detected = True
        up = world.torso_up()
        if up < 0.5:
            if self.risen:
                self.retries += 1
                self.risen = False
            self.fell = True
        elif self.fell and up > 0.8:
            self.risen = True
        standing = up > UPRIGHT and world.torso_height() > STAND_HEIGHT and world.feet_on_floor()
        if standing and self.fell:
            self.stand_since = now if self.stand_since is None else self.stand_since
            if now - self.stand_since >= STAND_FOR:
                self.recovered_at = self.stand_since
                return "recovered"
        else:
            self.stand_since = None
        if now - self.push_at >= self.limit:
            return "timeout"
        return None

    def result(self, world):
        if not self.fell:
            outcome = "no fall"
        elif self.recovered_at is None:
            outcome = "failure"
        else:
            outcome = "success" if self.retries == 0 else "partial"
        return {
            "direction": self.direction,
            "outcome": outcome,
            "fall_detected": self.detected,
            "retries": self.retries,
            "recovery_s": None if self.recovered_at is None else round(self.recovered_at - self.push_at, 3),
            "push_at": round(self.push_at, 3),
            "final_torso_up": round(world.torso_up(), 3),
            "final_torso_height": round(world.torso_height(), 3),
        }


def table(results):
    """Per direction: tries, first-try successes, partials, failures, falls detected."""
    rows = {}
    for r in results:
        row = rows.setdefault(r["direction"], {"tries": 0, "success": 0, "partial": 0, "failure": 0,
                                               "no fall": 0, "fall_detected": 0})
        row["tries"] += 1
        row[r["outcome"]] += 1
        row["fall_detected"] += int(r["fall_detected"] and r["outcome"] != "no fall")
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain-id", type=int, default=0)
    p.add_argument("--seed", type=int, default=0, help="episodes' pushes and randomisation")
    p.add_argument("--push", default="", help="directions to push in, comma-separated")
    p.add_argument("--tries", type=int, default=1, help="episodes per direction")
    p.add_argument("--time-limit", type=float, default=20.0, help="s from the push to recover")
    p.add_argument("--randomise", action="store_true", help="friction, masses, gains, IMU noise per episode")
    p.add_argument("--speed", type=float, default=1.0, help="real-time factor (with --clock; 0: unpaced)")
    p.add_argument("--clock", action="store_true", help="publish /clock and stamp with the simulation's time")
    p.add_argument("--duration", type=float, default=None, help="s of simulated time, then stop")
    p.add_argument("--log", default=None, help="episode results, one JSON line each")
    p.add_argument("--sent", default=None, help="every joint state and IMU message published, one JSON line each")
    p.add_argument("--filmstrip", default=None, help="a PNG of each episode, a frame every 1.5 s from the push")
    p.add_argument("--ready", default=None, help="a file created once the node's topics exist")
    p.add_argument("--wait-for-commands", action="store_true",
                   help="hold the robot standing, and start no episode, until the first command arrives")
    p.add_argument("--push-again", action="store_true",
                   help="push once more, the same way, 0.3 s after the robot first rises again")
    p.add_argument("--json", action="store_true", help="the table as JSON on stdout")
    a = p.parse_args()
    if (a.speed != 1.0 or a.filmstrip) and not a.clock:
        # Rendering stalls the loop: controllers must keep the simulation's time, not the wall's.
        p.error("--speed and --filmstrip need --clock: without it the messages are stamped by the wall clock")
    directions = [d for d in a.push.split(",") if d]
    for d in directions:
        if d not in DIRECTIONS:
            p.error(f"--push {d}: not one of {', '.join(DIRECTIONS)}")
    episodes = [(directions[i % len(directions)], i) for i in range(len(directions) * a.tries)]

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))

    node = ros.Node(a.domain_id)
    pub_joints = node.writer("/joint_states", ros.JointState)
    pub_imu = node.writer("/imu/data", ros.Imu)
    pub_game = node.writer("/gamestate", ros.GameState, ros.LATCHED)
    pub_clock = node.writer("/clock", ros.Clock) if a.clock else None
    commands = node.reader("/DynamixelController/command", ros.JointCommand)
    if a.ready:
        open(a.ready, "w").close()

    world = World(a.seed)
    film = None
    if a.filmstrip:
        from filmstrip import Filmstrip
        film = Filmstrip(world)
    origin_ns = time.time_ns()
    wall0 = time.monotonic()
    log = open(a.log, "a") if a.log else None
    sent = open(a.sent, "w") if a.sent else None
    results = []
    episode = None  # (judge, start time)
    next_episode = 0
    waiting = a.wait_for_commands
    if not episodes or waiting:
        world.reset()
    commanded = np.array([walkready()[j] for j in JOINTS])
    last_game = -1.0
    clipped = 0

    def begin(index):
        direction, k = episodes[index]
        rng = np.random.default_rng([a.seed, k])
        world.randomise(Randomisation.draw(rng) if a.randomise else Randomisation())
        world.reset(yaw=rng.uniform(-math.pi, math.pi))
        t0 = world.time
        push_at = t0 + HOLD + rng.uniform(1.0, 2.0)
        impulse = rng.uniform(*IMPULSE[direction])
        return {"judge": Judge(direction, push_at, a.time_limit), "start": t0, "impulse": impulse,
                "pushed": False, "index": k, "again_at": None, "pushed_again": False}

    while not stop:
        if episode is None and next_episode < len(episodes) and not waiting:
            episode = begin(next_episode)
            next_episode += 1
        now = world.time
        # The newest command wins; joints it leaves out keep their goal.
        for s in commands.take(N=100):
            if isinstance(s, ros.JointCommand):
                for name, value in zip(s.joint_names, s.positions):
                    i = JOINT_INDEX.get(name)
                    if i is not None and math.isfinite(value):
                        commanded[i] = value
                waiting = False
        held = waiting or (episode is not None and now < episode["start"] + HOLD)
        if not held:
            goal = np.clip(commanded, world.low, world.high)
            clipped += int(np.any(goal != commanded))
            world.command(dict(zip(JOINTS, goal)))
        if film and episode is not None and not episode.get("filmed") and now >= episode["judge"].push_at - 0.5:
            film.begin(f"{episode['judge'].direction} (push {episode['impulse']:.1f} N s)", episode["judge"].push_at)
            episode["filmed"] = True
        if episode is not None and not episode["pushed"] and now >= episode["judge"].push_at:
            world.shove(episode["judge"].direction, episode["impulse"])
            episode["pushed"] = True
        if a.push_again and episode is not None and not episode["pushed_again"]:
            # The disturbance a recovery must survive: a second push as the robot comes up.
            if episode["again_at"] is None and episode["judge"].risen:
                episode["again_at"] = now + 0.3
            if episode["again_at"] is not None and now >= episode["again_at"]:
                world.shove(episode["judge"].direction, episode["impulse"])
                episode["pushed_again"] = True
        world.step(STEPS)
        now = world.time
        ns = origin_ns + int(now * 1e9) if a.clock else time.time_ns()
        publish(world, pub_joints, pub_imu, ns, sent)
        if pub_clock is not None:
            pub_clock.write(ros.Clock(clock=ros.stamp(ns)))
        if now - last_game >= 1.0:
            pub_game.write(ros.GameState(header=ros.header(ns)))
            last_game = now
        if episode is not None:
            if film:
                film.see(now, episode["judge"].direction)
            verdict = episode["judge"].see(world, now, world.goal)
            if verdict is not None:
                r = episode["judge"].result(world) | {"episode": episode["index"], "seed": a.seed,
                                                     "impulse": round(episode["impulse"], 3)}
                if a.push_again:
                    r["pushed_again"] = episode["pushed_again"]
                results.append(r)
                if film:
                    film.end(r["outcome"])
                print(json.dumps(r), file=sys.stderr, flush=True)
                if log:
                    log.write(json.dumps(r) + "\n")
                    log.flush()
                episode = None
                if next_episode >= len(episodes):
                    break
        if a.duration is not None and now >= a.duration:
            break
        if a.speed > 0:
            ros.sleep_until(wall0 + now / a.speed)

    if film:
        film.save(a.filmstrip)
    summary = {"table": table(results), "episodes": len(results), "clipped_commands": clipped,
               "simulated_s": round(world.time, 3), "wall_s": round(time.monotonic() - wall0, 3)}
    if a.json:
        print(json.dumps(summary))
    else:
        for d, row in summary["table"].items():
            print(f"{d:6} {row['success']}/{row['tries']} at the first try, {row['partial']} after retries, "
                  f"{row['failure']} failed, {row['no fall']} did not fall, fall detected {row['fall_detected']}")


JOINT_INDEX = {j: i for i, j in enumerate(JOINTS)}


def publish(world, pub_joints, pub_imu, ns, sent):
    h = ros.header(ns)
    positions = world.joint_positions().tolist()
    pub_joints.write(ros.JointState(
        header=h, name=list(JOINTS), position=positions,
        velocity=world.joint_velocities().tolist(), effort=world.joint_efforts().tolist()))
    q, gyro, accel = world.imu()
    if sent is not None:
        sent.write(json.dumps({"stamp_ns": ns, "t": round(world.time, 4), "position": positions,
                               "orientation": list(q)}) + "\n")
    cov = [0.0] * 9
    pub_imu.write(ros.Imu(
        header=ros.header(ns, "imu_frame"),
        orientation=ros.Quaternion(*q), orientation_covariance=cov,
        angular_velocity=ros.Vector3(*gyro.tolist()), angular_velocity_covariance=cov,
        linear_acceleration=ros.Vector3(*accel.tolist()), linear_acceleration_covariance=cov))


if __name__ == "__main__":
    main()
