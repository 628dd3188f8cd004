"""excavator_payload: onboard payload weighing for hydraulic excavators.

The core modules (machine, kinematics, cylinders, dynamics, identification,
estimation, lifts) are pure numpy and know nothing of ROS; `nodes/` and
`bags` are the only places that touch rclpy and rosbags.
"""
__version__ = '0.1.0'
