"""The detector, tracker and servo nodes in one process, on one executor.

``ros2 run diver_follow follower`` starts the same three nodes (names ``detector``,
``tracker``, ``servo``; the same topics, parameters and YAML blocks) that the three
executables start one per process, the way a component container runs them. The
spectra and the track pass from node to node as direct calls on the executor's thread
(``link_in_process``), not through DDS, so image to thrust is shorter; every topic is
still published for others, but spectra and tracks other processes publish are not used
by this process's tracker and servo. The three-process shape stays for debugging and for
spreading the nodes over machines.
"""

from __future__ import annotations

from diver_follow.nodes.common import run_nodes
from diver_follow.nodes.detector import DetectorNode
from diver_follow.nodes.servo import ServoNode
from diver_follow.nodes.tracker import TrackerNode


def link_in_process(nodes) -> None:
    """The tracker takes the detector's spectra and the servo the tracker's track as
    direct calls on the executor's thread (``LocalInput``), the way intra-process
    communication does in a component container; every topic is still published."""
    detector, tracker, servo = nodes
    tracker.take_spectra_from(detector)
    servo.take_track_from(tracker)


def main(args=None):
    return run_nodes([DetectorNode, TrackerNode, ServoNode], args,
                     ready="follower ready (in process: detector -> tracker -> servo)",
                     link=link_in_process)


if __name__ == "__main__":
    raise SystemExit(main())
