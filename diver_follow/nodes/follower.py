"""The detector, tracker and servo nodes in one process, on one executor.

``ros2 run diver_follow follower`` starts the same three nodes (names ``detector``,
``tracker``, ``servo``; the same topics, parameters and YAML blocks) that the three
executables start one per process, the way a component container runs them: messages
between them never leave the process, so image to thrust is shorter. The three-process
shape stays for debugging and for spreading the nodes over machines.
"""

from __future__ import annotations

from diver_follow.nodes.common import run_nodes
from diver_follow.nodes.detector import DetectorNode
from diver_follow.nodes.servo import ServoNode
from diver_follow.nodes.tracker import TrackerNode


def main(args=None):
    return run_nodes([DetectorNode, TrackerNode, ServoNode], args, ready="follower ready")


if __name__ == "__main__":
    raise SystemExit(main())
