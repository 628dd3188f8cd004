"""The rclpy side: the three nodes, the pipeline, the monitor and what they share.

Importing this package gives the process one BLAS thread (`threads.single_blas_thread`) before a
node module imports numpy: the node executables start here.
"""
from excavator_payload.threads import single_blas_thread

single_blas_thread()
