"""Messages to arrays and back: the only place where the nodes touch message layouts.

- Sensor messages arrive serialized (`raw=True` subscriptions) and are decoded
  by the suite's one codec (`bags.codec`: struct at the fixed CDR offsets of
  Jazzy's `sensor_msgs/msg/Imu`, `std_msgs/msg/Float64MultiArray` and
  `rosgraph_msgs/msg/Clock`, the very rules the bag reader applies): rclpy's
  generic deserializer builds nested Python objects and costs about 70 µs per
  IMU message, four of them per sample. Anything else (big-endian CDR, a
  filled layout the codec leaves alone) goes through
  `rclpy.serialization.deserialize_message`.
- `sensor_ingest` publishes the arm state as a JointState (`joint_state_rows`),
  `payload_estimator` turns the joint torques back into the raw channels of
  `signals.raw_channels` (`raw_channels_from_joint_rows`), the same numbers
  the offline path computes from the bag.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from excavator_payload import kinematics, signals
from excavator_payload.bags import codec
from excavator_payload.bags.streams import stamp_seconds as _stamp_float
from excavator_payload.kinematics import ArmState

JOINT_NAMES: tuple[str, ...] = ('boom', 'stick', 'bucket', 'cabin_pitch', 'cabin_roll', 'slew')
"""Names of the JointState entries: position [θ2, θ3, θ4, φ, ρ, 0], velocity [θ̇2, θ̇3, θ̇4,
ε̇_cabin, 0, ω_s]."""
N_JOINTS = len(JOINT_NAMES)
MIN_QUATERNION_NORM = 1e-6

_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


class BadMessage(ValueError):
    """A message that cannot be used; `reason` is the key it is counted under in /diagnostics."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class ImuSample:
    """One IMU message: header stamp [s], orientation xyzw, gyro [rad/s], specific force [m/s²]."""

    stamp: float
    quat: tuple[float, float, float, float]
    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]


def stamp_seconds(stamp: Time) -> float:
    """A header stamp in float seconds, the float the bag reader makes of the same stamp."""
    return _stamp_float(stamp.sec, stamp.nanosec)


def seconds_to_stamp(t: float, out: Time | None = None) -> Time:
    """Float seconds to a builtin_interfaces Time (nanoseconds rounded), into `out` if given."""
    stamp = Time() if out is None else out
    stamp.sec, stamp.nanosec = _sec_nsec(t)
    return stamp


def _sec_nsec(t: float) -> tuple[int, int]:
    """(sec, nanosec) of float seconds, nanoseconds rounded (a stamp's two fields)."""
    sec = math.floor(t)
    nsec = round((t - sec) * 1e9)
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), nsec


def _rclpy(msgtype: type) -> codec.Deserialize:
    return lambda raw: deserialize_message(raw, msgtype)


_IMU = _rclpy(Imu)
_PRESSURES = _rclpy(Float64MultiArray)
_CLOCK = _rclpy(Clock)


def decode_imu(raw: bytes) -> ImuSample:
    """An Imu message from its CDR bytes;
    BadMessage('undecodable'|'nonfinite'|'zero_quaternion')."""
    try:
        sec, nsec, v = codec.decode_imu(raw, _IMU)
    except codec.Undecodable:
        raise BadMessage('undecodable') from None
    if not _finite(v):
        raise BadMessage('nonfinite')
    quat = (v[0], v[1], v[2], v[3])
    if math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]) < MIN_QUATERNION_NORM:
        raise BadMessage('zero_quaternion')
    return ImuSample(_stamp_float(sec, nsec), quat, (v[4], v[5], v[6]), (v[7], v[8], v[9]))


def decode_pressures(raw: bytes) -> tuple[float, ...]:
    """The `data` of a Float64MultiArray from its CDR bytes (any length);
    BadMessage('undecodable')."""
    try:
        return codec.decode_pressure(raw, _PRESSURES)
    except codec.Undecodable:
        raise BadMessage('undecodable') from None


def decode_clock(raw: bytes) -> float:
    """The time of a rosgraph_msgs/Clock message [s] from its CDR bytes."""
    try:
        return _stamp_float(*codec.decode_clock(raw, _CLOCK))
    except codec.Undecodable:
        raise BadMessage('undecodable') from None


def joint_state_rows(state: ArmState, gyro_cabin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,6) positions [θ2, θ3, θ4, φ, ρ, 0] and velocities [θ̇2, θ̇3, θ̇4, ε̇_cabin, 0, ω_s] of an
    ArmState."""
    n = state.phi.shape[0]
    pos = np.zeros((n, N_JOINTS))
    vel = np.zeros((n, N_JOINTS))
    pos[:, 0:3] = state.theta
    pos[:, 3] = state.phi
    pos[:, 4] = state.roll
    vel[:, 0:3] = state.dtheta
    vel[:, 3] = kinematics.in_plane_rate(gyro_cabin)
    vel[:, 5] = state.omega_s
    return pos, vel


def raw_channels_from_joint_rows(gravity: float, position: np.ndarray, velocity: np.ndarray,
                                 effort: np.ndarray) -> np.ndarray:
    """(N, signals.N_CHANNELS) raw channels, as `signals.raw_channels` lays them out, from
    joint-state rows.

    Elevations ε2 = φ + θ2, ε23 = ε2 + θ3, ε234 = ε23 + θ4 (the sums `kinematics.arm_state`
    forms); in-plane gyro rates likewise from ε̇_cabin and the joint rates; g·cos ρ;
    ω_s; the joint torques τ2, τ3, τ4 from the effort; the cabin's gyro rate ε̇_cabin.
    A channel this function does not know stays NaN, so a change of the layout shows.
    """
    pos = np.asarray(position, dtype=float)
    vel = np.asarray(velocity, dtype=float)
    out = np.full((pos.shape[0], signals.N_CHANNELS), np.nan)
    phi = pos[:, 3]
    eps2 = phi + pos[:, 0]
    eps23 = eps2 + pos[:, 1]
    out[:, 0] = eps2
    out[:, 1] = eps23
    out[:, 2] = eps23 + pos[:, 2]
    out[:, signals.PHI] = phi
    out[:, signals.G_PLANE] = gravity * np.cos(pos[:, 4])
    out[:, signals.OMEGA_S] = vel[:, 5]
    rate2 = vel[:, 3] + vel[:, 0]
    rate23 = rate2 + vel[:, 1]
    gyro = out[:, signals.GYRO]
    gyro[:, 0] = rate2
    gyro[:, 1] = rate23
    gyro[:, 2] = rate23 + vel[:, 2]
    out[:, signals.TAU] = np.asarray(effort, dtype=float)[:, 0:3]
    out[:, signals.CABIN_RATE] = vel[:, 3]
    return out


def _names_block(names: Sequence[str]) -> bytes:
    """CDR of header.frame_id '' and the name sequence, from payload offset 8 (after the stamp)."""
    out = bytearray(_U32.pack(1) + b'\0')
    out += b'\0' * (-len(out) % 4) + _U32.pack(len(names))
    for name in names:
        out += b'\0' * (-(len(out) + 8) % 4)
        data = name.encode() + b'\0'
        out += _U32.pack(len(data)) + data
    return bytes(out)


_JOINT_PREFIX = _names_block(JOINT_NAMES)
_ENCAPSULATION = b'\x00\x01\x00\x00'


def _double_seq(values: Sequence[float], offset: int) -> bytes:
    """CDR of a sequence<double> starting at payload offset `offset`."""
    pad = -offset % 4
    head = b'\0' * pad + _U32.pack(len(values))
    if not len(values):
        return head
    pad8 = -(offset + len(head)) % 8
    return head + b'\0' * pad8 + struct.pack(f'<{len(values)}d', *values)


def encode_joint_state(t: float, position: Sequence[float], velocity: Sequence[float],
                       effort: Sequence[float] = ()) -> bytes:
    """CDR bytes of a sensor_msgs/JointState with JOINT_NAMES, stamp t [s] and the given rows.

    Byte for byte what `rclpy.serialization.serialize_message` makes of the same message
    (the tests check it), at a fraction of the cost of building the Python message.
    """
    out = bytearray(_ENCAPSULATION)
    out += _STAMP.pack(*_sec_nsec(t)) + _JOINT_PREFIX
    for values in (position, velocity, effort):
        out += _double_seq(values, len(out) - 4)
    return bytes(out)


@dataclass(frozen=True)
class JointRows:
    """One of our JointStates: stamp [s], position, velocity, effort (tuples)."""

    stamp: float
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def _read_double_seq(raw: bytes, pos: int) -> tuple[tuple[float, ...], int]:
    pos += -(pos - 4) % 4
    (count,) = _U32.unpack_from(raw, pos)
    pos += 4
    if not count:
        return (), pos
    pos += -(pos - 4) % 8
    end = pos + 8 * count
    if end > len(raw):
        raise BadMessage('undecodable')
    return struct.unpack_from(f'<{count}d', raw, pos), end


def decode_joint_state(raw: bytes) -> JointRows:
    """A JointState from its CDR bytes; BadMessage('undecodable')."""
    try:
        if raw.startswith(_ENCAPSULATION, 0) and raw.startswith(_JOINT_PREFIX, 12):
            sec, nsec = _STAMP.unpack_from(raw, 4)
            pos = 12 + len(_JOINT_PREFIX)
            seqs = []
            for _ in range(3):
                values, pos = _read_double_seq(raw, pos)
                seqs.append(values)
            return JointRows(_stamp_float(sec, nsec), *seqs)
        msg = deserialize_message(raw, JointState)
    except (struct.error, ValueError, TypeError):
        raise BadMessage('undecodable') from None
    except Exception:  # noqa: BLE001 - rclpy's deserializer: any failure is one bad message
        raise BadMessage('undecodable') from None
    return JointRows(stamp_seconds(msg.header.stamp), tuple(msg.position), tuple(msg.velocity),
                     tuple(msg.effort))


def checked_rows(rows: JointRows, need_effort: bool) -> JointRows:
    """The rows of one of our JointStates if they have our layout; BadMessage('layout').

    NaN values are allowed: they mark a sample whose angles are unknown (no IMU yet, a
    four-bar that cannot close), which the estimator counts as invalid, as offline.
    """
    if (len(rows.position) != N_JOINTS or len(rows.velocity) != N_JOINTS
        or (need_effort and len(rows.effort) < 3)):
        raise BadMessage('layout')
    return rows


def rows_finite(rows: JointRows) -> bool:
    """Whether position, velocity and effort are all finite."""
    return _finite(rows.position) and _finite(rows.velocity) and _finite(rows.effort)


def _finite(values: Sequence[float]) -> bool:
    """All finite (a sum of finite sensor values is finite; NaN or inf anywhere makes it not)."""
    return math.isfinite(sum(values))


def plain(value: Any) -> Any:
    """Parameter values as the core's parsers take them: array.array and tuples become lists."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value
