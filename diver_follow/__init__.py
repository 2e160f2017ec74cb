"""diver_follow: find, track and follow a scuba diver with a camera (ROS 2 Jazzy).

The algorithm lives in ROS-free modules (image, spectra, tracking, control); the
nodes in ``diver_follow.nodes`` are thin rclpy glue around them.
"""

__version__ = "0.1.0"
