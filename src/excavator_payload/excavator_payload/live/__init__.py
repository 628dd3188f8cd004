"""What the live demo (`excavator-payload demo`, its live part) needs to run the node suite.

`processes` starts the installed node executables as child processes on a private ROS domain,
`session` is this process's side of DDS (a private rclpy context, its nodes and executor), `demo`
weighs a bag through the running nodes. Benchmarks and tests use the first two as well; none of
this is loaded by a node process.
"""
