"""The live tools around the node suite: `replay` (`excavator-payload replay`: a bag published
at its pace, the one live tool that reads bags) and what the live demo (`excavator-payload demo`,
its live part) needs to run the nodes.

`processes` starts the installed node executables as child processes on a private ROS domain,
`session` is this process's side of DDS (a private rclpy context, its nodes and executor), `demo`
weighs a bag through the running nodes. Benchmarks and tests use the first two as well; none of
this is loaded by a node process.
"""
