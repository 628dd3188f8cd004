"""The contract's five sensor topics and their message types (contract section 2).

Kept free of anything heavy (no rosbags, no rclpy): the nodes take their
default topic names from here at start, the bag reader and writer too.
"""
from __future__ import annotations

from dataclasses import dataclass

from excavator_payload.samples import IMU_NAMES

IMU_TYPE = 'sensor_msgs/msg/Imu'
PRESSURE_TYPE = 'std_msgs/msg/Float64MultiArray'


@dataclass(frozen=True)
class Topics:
    """The contract's five topic names (defaults of section 2), each overridable."""

    cabin: str = '/excavator/imu/cabin'
    boom: str = '/excavator/imu/boom'
    stick: str = '/excavator/imu/stick'
    bucket: str = '/excavator/imu/bucket'
    pressures: str = '/excavator/hydraulics/pressures'

    def imu(self, name: str) -> str:
        """Topic of the IMU stream `name` (cabin, boom, stick, bucket)."""
        if name not in IMU_NAMES:
            raise KeyError(f'unknown IMU {name!r}; expected one of {IMU_NAMES}')
        return str(getattr(self, name))

    def streams(self) -> list[tuple[str, str, str]]:
        """(stream name, topic, message type) of the five streams, IMUs first."""
        imus = [(n, self.imu(n), IMU_TYPE) for n in IMU_NAMES]
        return [*imus, ('pressures', self.pressures, PRESSURE_TYPE)]


__all__ = ['IMU_TYPE', 'PRESSURE_TYPE', 'Topics']
