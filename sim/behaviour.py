"""The expert: the Bit-Bots' fall handling as their motion stack (the HCM) does it, in plain
Python with no network, so that `expert_node.py` runs it on ROS 2 and the tests can step it.

From the IMU alone it decides that the robot is falling (and plays the protective pose), that
it lies still on its front, back or side, and plays the team's keyframe animations to stand up:
a side first turned over, then the stand-up for front or back, then walkready. Thresholds are
the team's `hcm_wolfgang.yaml` (MIT, Hamburg Bit-Bots; docs/sim.md).
"""

import math

from world import JOINTS, load_animation, walkready

# hcm_wolfgang.yaml
FALLING_GYRO = {"pitch": 7.0, "roll": 7.0}  # rad/s
FALLING_ORIENTATION = {"pitch": 45.0, "roll": 60.0}  # degrees: the point of no return
FALLEN_ORIENTATION = 60.0  # degrees: lying on that side
FALLEN_STILL = 0.2  # rad/s: the fall is over
SMOOTH_THRESHOLD = 0.04  # s a fall must last to count

# Below this lean (degrees) after a stand-up the robot counts as standing again.
UPRIGHT = 30.0


def fused_roll_pitch(q):
    """Fused roll and pitch (degrees) of an orientation (x, y, z, w): the tilt of the torso's
    axes against gravity, defined past 90 degrees as the HCM needs (Allgeuer's fused angles)."""
    x, y, z, w = q
    # The world's z axis in the torso's frame: the third row of the rotation matrix.
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, -r20))))
    roll = math.degrees(math.asin(max(-1.0, min(1.0, r21))))
    return roll, pitch


def _fall_quantity(threshold_orientation, threshold_gyro, angle, rate):
    """How hard the robot falls about one axis: zero while it moves back towards upright and
    has not passed the point of no return, else the rate once it beats a threshold that
    shrinks the further the robot leans."""
    towards_upright = (angle > 0) != (rate > 0)
    past_return = abs(angle) > threshold_orientation
    if towards_upright and not past_return:
        return 0.0
    scale = max((threshold_orientation - abs(angle)) / threshold_orientation, 0.0)
    if threshold_gyro * scale < abs(rate):
        return abs(rate) * (1 - scale)
    return 0.0


def falling_direction(q, gyro):
    """"front", "back", "left", "right" while the robot falls that way, else None."""
    roll, pitch = fused_roll_pitch(q)
    qr = _fall_quantity(FALLING_ORIENTATION["roll"], FALLING_GYRO["roll"], roll, gyro[0])
    qp = _fall_quantity(FALLING_ORIENTATION["pitch"], FALLING_GYRO["pitch"], pitch, gyro[1])
    if max(qr, qp) <= 0.0:
        return None
    if qp >= qr:
        return "front" if pitch > 0 else "back"
    return "right" if roll > 0 else "left"


def lying_on(q):
    """The side the robot lies on ("front", "back", "left", "right"), or None while upright."""
    roll, pitch = fused_roll_pitch(q)
    if pitch > FALLEN_ORIENTATION:
        return "front"
    if pitch < -FALLEN_ORIENTATION:
        return "back"
    if roll > FALLEN_ORIENTATION:
        return "right"
    if roll < -FALLEN_ORIENTATION:
        return "left"
    return None


class FallDetector:
    """A fall as the HCM confirms it: seen falling for `smooth_threshold` s on end."""

    def __init__(self):
        self.since = None

    def see(self, now, q, gyro):
        """The direction of a confirmed fall at `now`, else None."""
        direction = falling_direction(q, gyro)
        if direction is None:
            self.since = None
            return None
        if self.since is None:
            self.since = now
        return direction if now - self.since >= SMOOTH_THRESHOLD else None


class Animation:
    """A keyframe animation played from the posture it starts at: each keyframe's goals reached
    over its duration along a smooth step (zero velocity at both ends, as the team's spline
    animations are), then held for its pause. Joints a keyframe leaves out keep their goal."""

    def __init__(self, name, start_posture, start_time):
        self.name = name
        self.t0 = start_time
        self.segments = []
        t, pose = start_time, dict(start_posture)
        for duration, pause, goals in load_animation(name):
            target = dict(pose) | goals
            self.segments.append((t, max(duration, 1e-3), pose, target))
            t += max(duration, 1e-3) + pause
            pose = target
        self.end = t
        self.final = pose

    def at(self, now):
        """The goals at `now`; past the end, the last keyframe's."""
        for t, duration, a, b in self.segments:
            if now < t + duration:
                s = min(max((now - t) / duration, 0.0), 1.0)
                s = s * s * (3 - 2 * s)
                return {j: a[j] + (b[j] - a[j]) * s for j in b}
            # in this keyframe's pause, or later
        return dict(self.final)

    def done(self, now):
        return now >= self.end


class Expert:
    """The stand-up behaviour, a state machine over the IMU: `tick(now, q, gyro)` gives the
    joint goals to command at `now` (all 20 joints, radians)."""

    def __init__(self, posture=None):
        self.posture = dict(walkready() if posture is None else posture)
        self.state = "standing"
        self.animation = None
        self.detector = FallDetector()
        self.still_since = None
        self.goals = dict(self.posture)
        self.events = []  # (time, what): falls detected, animations started, stood up

    def _play(self, name, now):
        self.animation = Animation(name, self.goals, now)
        self.events.append((now, name))

    def tick(self, now, q, gyro):
        rate = math.sqrt(sum(g * g for g in gyro))
        if self.state == "standing":
            direction = self.detector.see(now, q, gyro)
            if direction is not None:
                self.state = "falling"
                self.events.append((now, "fall " + direction))
                self._play("falling_" + direction, now)
            elif lying_on(q) is not None:
                # Down without a fall seen (laid down, or a slow topple): get up all the same.
                self.state = "falling"
                self.events.append((now, "fallen"))
        elif self.state == "falling":
            # Wait until the robot lies still, then get up from the side it lies on.
            if rate < FALLEN_STILL and lying_on(q) is not None:
                self.still_since = now if self.still_since is None else self.still_since
            else:
                self.still_since = None
            if self.still_since is not None and now - self.still_since >= 0.2:
                self._get_up(now, q)
        elif self.state in ("turning", "standing_up"):
            if self.animation.done(now):
                if self.state == "turning" or lying_on(q) is not None:
                    # Turned over (or the stand-up failed): lie still, then go again.
                    self.state = "falling"
                    self.still_since = None
                else:
                    self.state = "walkready"
                    self._play("walkready", now)
        elif self.state == "walkready":
            if self.animation.done(now):
                roll, pitch = fused_roll_pitch(q)
                self.state = "standing"
                self.animation = None
                self.goals = dict(self.posture)
                if max(abs(roll), abs(pitch)) < UPRIGHT:
                    self.events.append((now, "stood up"))
        if self.animation is not None:
            self.goals = self.animation.at(now)
        return [self.goals[j] for j in JOINTS]

    def _get_up(self, now, q):
        side = lying_on(q)
        self.still_since = None
        if side in ("left", "right"):
            self.state = "turning"
            self._play("turning_back_" + side, now)
        else:
            self.state = "standing_up"
            self._play("stand_up_" + side, now)


class OpenLoop:
    """The open-loop baseline: the fall detected as the expert detects it, then the average
    recorded recovery for that direction (`recoveries.average`) played to its end with no
    further look at the robot, then walkready held. With `once`, a fall is looked for again
    only once the robot has stood upright (within `REARM_LEAN`, the judge's 20 degrees) for
    `REARM_S` since the last one: a fall during the playback, or a robot left lying after it, gets no second
    playback."""

    REARM_S = 1.0
    REARM_LEAN = 20.0  # degrees, as robot_node's judge counts upright

    def __init__(self, recoveries, posture=None, once=False):
        self.recoveries = recoveries  # {direction: [ticks, 20]} on the 20 ms grid
        self.posture = [dict(walkready() if posture is None else posture)[j] for j in JOINTS]
        self.detector = FallDetector()
        self.playing = None  # (direction, start time)
        self.events = []
        self.once = once
        self.armed = True
        self.upright_since = None

    def _rearm(self, now, q):
        roll, pitch = fused_roll_pitch(q)
        if max(abs(roll), abs(pitch)) > self.REARM_LEAN:
            self.upright_since = None
            return
        self.upright_since = now if self.upright_since is None else self.upright_since
        if now - self.upright_since >= self.REARM_S:
            self.armed = True
            self.events.append((now, "armed"))

    def tick(self, now, q, gyro):
        if not self.armed:
            # Standing counts while the track still plays: its end may come after the
            # robot is up (and the next push on its way).
            self._rearm(now, q)
        if self.playing is None:
            if not self.armed:
                return list(self.posture)
            direction = self.detector.see(now, q, gyro)
            if direction is not None:
                self.playing = (direction, now)
                self.armed = not self.once
                self.upright_since = None
                self.events.append((now, "fall " + direction))
            return list(self.posture)
        direction, t0 = self.playing
        track = self.recoveries[direction]
        i = int((now - t0) / 0.02)
        if i >= len(track):
            self.playing = None
            self.events.append((now, "played"))
            return list(self.posture)
        return [float(v) for v in track[i]]
