"""The rclpy nodes: thin glue around the pure modules.

A node's work per message is small and latency-bound, so BLAS and OpenCV thread pools
only spin and steal a core from the other nodes (measured by ``diver-follow bench``: the
detector node used 18-30 ms of CPU per frame with the default pools, 7 ms with one
thread). Node processes therefore default to one thread; set the variables below (or
``OPENCV_NUM_THREADS`` for ``run_node``) in the environment to override.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
