"""The rclpy nodes: thin glue around the pure modules.

A node's work per message is small and latency-bound, so BLAS and OpenCV thread pools
only spin and steal a core from the other nodes (``diver-follow bench`` reports the CPU
time per frame of each node process). Node processes therefore default to one thread; set
the variables below (or ``OPENCV_NUM_THREADS`` for ``run_nodes``) in the environment to
override.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
