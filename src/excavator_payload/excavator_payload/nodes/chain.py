"""The in-process hand-over between the nodes of `payload_pipeline`.

Run as separate processes, the nodes talk over their intermediate topics
(`topics.joint_states`, `topics.joint_torques`: sensor_msgs/JointState, one per
sample). In one process that costs, per sample and hop, a serialization, a DDS
write, a take and a decode, more than the sample's physics. So there a node
hands what it computed to the next one as a `JointBlock` (the arrays of the
samples of one tick), and publishes its topic only while something outside
listens to it (`ros2 topic echo`, `ros2 bag record`, a second estimator): a
lazy publisher, as image_transport keeps one. The samples, their order and
their values are those the messages would carry, so the pipeline weighs as the
three processes do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointBlock:
    """The samples of one tick as our JointStates carry them.

    t: (N,) sample times [s] (the header stamps); position, velocity: (N, 6) rows
    [θ2, θ3, θ4, φ, ρ, 0] and [θ̇2, θ̇3, θ̇4, ε̇_cabin, 0, ω_s] (`conversions.joint_state_rows`);
    pressures: (N, 6) the cylinder pressures each sample was paired with, as decoded (contract
    order, before `pressure_scale`), or None past the torque node; effort: (N, 6)
    [τ2, τ3, τ4, 0, 0, 0] [N·m], or None before it. NaN marks an invalid sample, as in the
    messages.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    pressures: np.ndarray | None = None
    effort: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])


__all__ = ['JointBlock']
