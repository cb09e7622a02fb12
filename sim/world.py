"""The simulated Wolfgang-OP's physics: the MuJoCo model, its servos, pushes and ground truth.

Nothing here talks to the network: `robot_node.py` puts this world on ROS 2, and the tests and
`evaluate.sh` drive it through that node only. Every number that is not in `wolfgang.xml` is here,
with where it comes from (docs/sim.md).
"""

import json
import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

# The 20 joints in soccerdata's canonical order (src/joints.rs), the Bit-Bots names.
JOINTS = [
    "HeadPan", "HeadTilt",
    "LShoulderPitch", "LShoulderRoll", "LElbow",
    "RShoulderPitch", "RShoulderRoll", "RElbow",
    "LHipYaw", "LHipRoll", "LHipPitch", "LKnee", "LAnklePitch", "LAnkleRoll",
    "RHipYaw", "RHipRoll", "RHipPitch", "RKnee", "RAnklePitch", "RAnkleRoll",
]

# No-load speed, rad/s (Dynamixel e-manual): MX-106 55 rpm and MX-64 78 rpm at 14.8 V,
# XH540-W270 46 rpm at 12 V. A set point moves towards its goal no faster, as the servo's
# own profile does.
SPEED = {"mx106": 55 * 2 * math.pi / 60, "mx64": 78 * 2 * math.pi / 60, "xh-540": 46 * 2 * math.pi / 60}

# Each joint's servo, as `wolfgang.xml`'s actuator classes have them.
SERVO = {j: "mx106" for j in JOINTS} | {
    "HeadPan": "mx64", "HeadTilt": "mx64", "LElbow": "mx64", "RElbow": "mx64",
    "LKnee": "xh-540", "RKnee": "xh-540",
}

# Directions of a push, as the unit force in the robot's heading frame (x forward, y left).
# A push "front" sends the robot falling onto its front.
DIRECTIONS = {"front": (1.0, 0.0), "back": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}


def load_animation(name):
    """A Bit-Bots keyframe animation (`animations/NAME.json`): [(duration, pause, goals rad)]."""
    with open(os.path.join(HERE, "animations", name + ".json")) as f:
        doc = json.load(f)
    return [
        (k["duration"], k.get("pause", 0.0), {j: math.radians(v) for j, v in k["goals"].items()})
        for k in doc["keyframes"]
    ]


def walkready():
    """The standing pose (radians by joint name): the last keyframe of `walkready`."""
    return dict(load_animation("walkready")[-1][2])


@dataclass
class Randomisation:
    """Domain randomisation of one episode (all factors 1 and noise 0: the nominal robot)."""

    friction: float = 1.0
    mass: float = 1.0
    gain: float = 1.0
    imu_noise: float = 0.0

    @staticmethod
    def draw(rng):
        return Randomisation(
            friction=rng.uniform(0.7, 1.2),
            mass=rng.uniform(0.92, 1.08),
            gain=rng.uniform(0.85, 1.15),
            imu_noise=rng.uniform(0.5, 1.5),
        )


class World:
    """One robot on a turf floor, stepped at the model's 2 ms."""

    def __init__(self, seed=0):
        self.model = mujoco.MjModel.from_xml_path(os.path.join(HERE, "wolfgang.xml"))
        self.data = mujoco.MjData(self.model)
        self.rng = np.random.default_rng(seed)
        m = self.model
        self.qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in JOINTS])
        self.vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in JOINTS])
        self.act = np.array([m.actuator(j).id for j in JOINTS])
        self.low = np.array([m.jnt_range[m.joint(j).id][0] for j in JOINTS])
        self.high = np.array([m.jnt_range[m.joint(j).id][1] for j in JOINTS])
        self.speed = np.array([SPEED[SERVO[j]] for j in JOINTS])
        self.torso = m.body("torso").id
        self.floor = m.geom("floor").id
        self.nominal = {
            "friction": m.geom_friction.copy(),
            "mass": m.body_mass.copy(),
            "inertia": m.body_inertia.copy(),
            "kp": m.actuator_gainprm[:, 0].copy(),
            "bias": m.actuator_biasprm[:, 1].copy(),
        }
        self.noise = 0.0
        self.goal = np.zeros(len(JOINTS))
        self.setpoint = np.zeros(len(JOINTS))
        self.push = None  # (start time, end time, force vector in the world)

    @property
    def time(self):
        return self.data.time

    def randomise(self, r):
        """Applies an episode's randomisation to the nominal model."""
        m, n = self.model, self.nominal
        m.geom_friction[:] = n["friction"]
        m.geom_friction[self.floor, 0] = n["friction"][self.floor, 0] * r.friction
        m.body_mass[:] = n["mass"] * r.mass
        m.body_inertia[:] = n["inertia"] * r.mass
        m.actuator_gainprm[:, 0] = n["kp"] * r.gain
        m.actuator_biasprm[:, 1] = n["bias"] * r.gain
        self.noise = r.imu_noise

    def reset(self, pose=None, yaw=0.0):
        """The robot standing in `pose` (walkready by default), its feet on the floor, at rest."""
        d, m = self.data, self.model
        # The clock runs on through resets: the simulation's time is the robot's time.
        now = d.time
        mujoco.mj_resetData(m, d)
        d.time = now
        pose = walkready() if pose is None else pose
        q = np.array([pose[j] for j in JOINTS])
        d.qpos[self.qadr] = q
        d.qpos[3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
        mujoco.mj_kinematics(m, d)
        # Lowest point of the collision geometry: the corners of boxes, the rims of cylinders.
        lowest = min(self._geom_bottom(g) for g in range(m.ngeom) if m.geom_bodyid[g] != 0)
        d.qpos[2] -= lowest
        self.goal[:] = q
        self.setpoint[:] = q
        d.ctrl[self.act] = q
        self.push = None
        mujoco.mj_forward(m, d)

    def _geom_bottom(self, g):
        m, d = self.model, self.data
        size, pos, rot = m.geom_size[g], d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
            return float(np.min(pos[2] + corners @ rot[2]))
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            axis = rot[:, 2]
            radial = size[0] * math.sqrt(max(0.0, 1 - axis[2] ** 2))
            return float(pos[2] - abs(axis[2]) * size[1] - radial)
        return float(pos[2] - m.geom_rbound[g])

    def command(self, positions):
        """Servo goals by joint name; a goal past a joint's limit is clipped to the limit."""
        for name, value in positions.items():
            i = JOINT_INDEX.get(name)
            if i is not None and math.isfinite(value):
                self.goal[i] = min(max(value, self.low[i]), self.high[i])

    def shove(self, direction, impulse, duration=0.1):
        """A push at the shoulders (0.2 m above the torso's origin, where a hand or another
        robot would hit): `impulse` N s over `duration` s, horizontal, in `direction`
        relative to the robot's heading."""
        fx, fy = DIRECTIONS[direction]
        yaw = self.heading()
        c, s = math.cos(yaw), math.sin(yaw)
        force = np.array([c * fx - s * fy, s * fx + c * fy, 0.0]) * impulse / duration
        self.push = (self.time, self.time + duration, force)

    def step(self, n=1):
        """`n` physics steps, the servos' set points slewing towards their goals."""
        m, d = self.model, self.data
        dt = m.opt.timestep
        for _ in range(n):
            delta = np.clip(self.goal - self.setpoint, -self.speed * dt, self.speed * dt)
            self.setpoint += delta
            d.ctrl[self.act] = self.setpoint
            d.xfrc_applied[self.torso] = 0.0
            if self.push is not None:
                t0, t1, force = self.push
                if t0 <= d.time < t1:
                    # xfrc_applied acts at the body's centre of mass: the torque adds the lever.
                    at = d.xpos[self.torso] + d.xmat[self.torso].reshape(3, 3) @ PUSH_POINT
                    d.xfrc_applied[self.torso, :3] = force
                    d.xfrc_applied[self.torso, 3:] = np.cross(at - d.xipos[self.torso], force)
                elif d.time >= t1:
                    self.push = None
            mujoco.mj_step(m, d)

    # What the robot's sensors say, noise included.

    def joint_positions(self):
        return self.data.qpos[self.qadr].copy()

    def joint_velocities(self):
        return self.data.qvel[self.vadr].copy()

    def joint_efforts(self):
        return self.data.actuator_force[self.act].copy()

    def imu(self):
        """(orientation xyzw, angular velocity, linear acceleration) in the IMU's frame, with
        the noise of an MPU-6500-class IMU after the robot's filter (scaled per episode)."""
        s = self.data.sensordata
        w, x, y, z = s[0:4]
        gyro = s[4:7] + self.rng.normal(0, 0.005 * self.noise, 3)
        accel = s[7:10] + self.rng.normal(0, 0.05 * self.noise, 3)
        # Orientation noise: a small random rotation (about 0.3 degrees at scale 1).
        e = self.rng.normal(0, 0.005 * self.noise, 3) / 2
        nw, nx, ny, nz = _qmul((1.0, *e), (w, x, y, z))
        n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        return (nx / n, ny / n, nz / n, nw / n), gyro, accel

    # Ground truth, for judging: never sent to a controller.

    def torso_up(self):
        """The torso's z axis's vertical component: 1 upright, 0 lying, -1 upside down."""
        return float(self.data.xmat[self.torso][8])

    def torso_height(self):
        return float(self.data.xpos[self.torso][2])

    def torso_speed(self):
        return float(np.linalg.norm(self.data.qvel[0:6]))

    def heading(self):
        r = self.data.xmat[self.torso].reshape(3, 3)
        return math.atan2(r[1, 0], r[0, 0])

    def feet_on_floor(self):
        """Whether both feet touch the floor (contacts of the foot bodies with the floor)."""
        m, d = self.model, self.data
        feet = {m.body("l_foot").id, m.body("r_foot").id}
        touching = set()
        for c in d.contact[: d.ncon]:
            pair = {m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]}
            if 0 in pair:
                touching |= pair & feet
        return touching == feet


# Where a push lands, in the torso's frame.
PUSH_POINT = np.array([0.0, 0.0, 0.2])

JOINT_INDEX = {j: i for i, j in enumerate(JOINTS)}


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )
