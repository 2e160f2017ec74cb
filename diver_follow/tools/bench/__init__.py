"""``diver-follow bench``: what the pipeline costs, against the floor and against peers.

One run measures and prints, as it goes:

1. per-stage cost of the detector core (``image.to_luminance`` on a sensor_msgs/Image-shaped
   object, validation, reduction + Gaussian sampling, trajectory gather, DFT, scoring), the
   candidate conversion, ``DiverTracker.step`` and ``ServoController.update`` at 320x240,
   640x480, 768x576 and 1280x720 for mono8 and bgr8, frames/s on ONE core and peak RSS;
2. the floor: reading the frame and reducing it to the detector's working size (colour
   conversion + ``cv2.resize(INTER_AREA)``) and the ratio detector / floor;
3. how the cost grows with ``num_angles``, ``anchors_x`` x ``anchors_y``, ``window_s`` and
   ``work_width``;
4. peers: OpenCV's MOSSE, KCF, CSRT and MIL (contrib build, in a separate venv, ``bench_venv()``,
   made only by ``diver-follow bench --peers-setup``; without it they are skipped)
   initialised on the ground-truth box, on the same generated scenes as our offline
   pipeline: frames/s and hit rate;
5. end-to-end latency, camera publish -> thrust, through the node processes in both shapes:
   three processes (detector, tracker, servo) and the one-process follower.

The package: ``common`` (settings, the one-core environment, the table printer), ``core``
(items 1-3), ``peers`` (item 4), ``latency`` (item 5), ``run`` (the targets, ``run_bench``
and ``main``, which ``python -m diver_follow.tools.bench`` runs).

Items 1-3 run in a subprocess with every BLAS/OpenMP pool and OpenCV at one thread (the
variables have to be set before numpy loads). Frames are rendered once up front by
``diver_follow.footage.render_scene`` and are not timed. ``run_bench`` returns everything
as a JSON-able dict (``diver-follow bench --json``).
"""

from .common import (BENCH_VENV_ENV, ENCODINGS, PEER_SCENES, PEERS, QUICK_SIZES, SIZES,
                     TARGETS, machine, one_core_env)
from .core import core_bench, measure_floor, measure_pipeline, run_core_subprocess
from .latency import run_latency
from .peers import bench_venv, peer_python, run_peers, setup_peer_venv
from .run import check_targets, main, run_bench

__all__ = [
    "BENCH_VENV_ENV", "ENCODINGS", "PEER_SCENES", "PEERS", "QUICK_SIZES", "SIZES", "TARGETS",
    "bench_venv", "check_targets", "core_bench", "machine", "main", "measure_floor",
    "measure_pipeline", "one_core_env", "peer_python", "run_bench", "run_core_subprocess",
    "run_latency", "run_peers", "setup_peer_venv",
]
