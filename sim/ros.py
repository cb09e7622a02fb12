"""ROS 2 on Eclipse Cyclone DDS with no ROS installed: the messages the simulated robot and
the expert exchange, declared as ROS 2's IDL maps them (final structs, XCDR1), under ROS 2's
middleware names (topic `rt/<name>`, type `<pkg>::msg::dds_::<Type>_`)."""

import time
from dataclasses import dataclass, field

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float64, int16, int32, sequence, uint8, uint16, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
@final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
@final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
@final
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
@final
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
@final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
@final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
@final
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header
    orientation: Quaternion
    orientation_covariance: array[float64, 9]
    angular_velocity: Vector3
    angular_velocity_covariance: array[float64, 9]
    linear_acceleration: Vector3
    linear_acceleration_covariance: array[float64, 9]


@dataclass
@final
class JointCommand(IdlStruct, typename="bitbots_msgs::msg::dds_::JointCommand_"):
    # bitbots_msgs/JointCommand as of RoboCup 2024 (schemas/ros2/bitbots_msgs/msg).
    header: Header
    joint_names: sequence[str]
    positions: sequence[float64]
    velocities: sequence[float64]
    accelerations: sequence[float64]
    max_currents: sequence[float64]


@dataclass
@final
class GameState(IdlStruct, typename="game_controller_hl_interfaces::msg::dds_::GameState_"):
    # game_controller_hl_interfaces/GameState (schemas/ros2/game_controller_hl_interfaces/msg).
    header: Header
    game_state: uint8 = 3
    secondary_state: uint8 = 0
    secondary_state_team: uint8 = 0
    secondary_state_mode: uint8 = 0
    first_half: bool = True
    own_score: uint8 = 0
    rival_score: uint8 = 0
    seconds_remaining: int16 = 600
    secondary_seconds_remaining: int16 = 0
    has_kick_off: bool = False
    penalized: bool = False
    seconds_till_unpenalized: uint16 = 0
    team_color: uint8 = 0
    drop_in_team: bool = False
    drop_in_time: uint16 = 0
    penalty_shot: uint8 = 0
    single_shots: uint16 = 0
    coach_message: str = ""
    team_mates_with_penalty: sequence[bool] = field(default_factory=list)
    team_mates_with_red_card: sequence[bool] = field(default_factory=list)


PLAYING = 3

# Sensors and commands: reliable, the newest few kept (a reliable writer serves best-effort
# readers too). The game state is latched (transient local), as the game controller's is.
STREAM = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))
LATCHED = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(1),
)
NEWEST = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns, frame=""):
    return Header(stamp=stamp(ns), frame_id=frame)


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


class Node:
    """A participant in a ROS 2 domain with writers and readers by ROS topic name."""

    def __init__(self, domain_id=0):
        self.dp = DomainParticipant(domain_id)

    def writer(self, topic, kind, qos=STREAM):
        return DataWriter(self.dp, Topic(self.dp, "rt" + topic, kind), qos=qos)

    def reader(self, topic, kind, qos=NEWEST):
        return DataReader(self.dp, Topic(self.dp, "rt" + topic, kind), qos=qos)


def sleep_until(deadline):
    """Sleeps until `time.monotonic()` reaches `deadline` (at once if it has)."""
    left = deadline - time.monotonic()
    if left > 0:
        time.sleep(left)
