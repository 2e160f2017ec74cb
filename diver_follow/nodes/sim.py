"""Node ``sim``: closed-loop simulator. SYNTHETIC camera images from a virtual camera
whose pose integrates ``cmd_thrust``, so following can be tested end to end.

Publishes ``image`` (sensor_msgs/Image bgr8, sensor-data QoS) and ``ground_truth``
(diagnostic_msgs/DiagnosticArray, one status per visible diver, layout as in the bags)
at ``fps``; subscribes ``cmd_thrust`` (geometry_msgs/WrenchStamped). Frames are stamped
with the node's clock. A tick that finds the context shut down (a signal) publishes
nothing and raises nothing: a stop is not an error.
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import Image

from diver_follow import image as im
from diver_follow.footage.simcore import SIM_PARAMS, ClosedLoopSim, SimConfig
from diver_follow.nodes.common import CAMERA_QOS, COMMAND_QOS, STREAM_QOS, now_sec, run_node
from diver_follow.params import ParamBinding, warn_unknown_parameters


def truth_message(truth, header):
    """Ground truth as in the bags (``bags.truth_values``), with rclpy message classes."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    from diver_follow.bags import truth_values

    arr = DiagnosticArray()
    arr.header = header
    arr.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name=f"diver/{d.id}",
                                   message="diver", hardware_id="synthetic",
                                   values=[KeyValue(key=k, value=v)
                                           for k, v in truth_values(d)])
                  for d in truth.divers]
    return arr


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("sim", **kwargs)
        self.params = ParamBinding(self, SIM_PARAMS, SimConfig, self._on_params)
        warn_unknown_parameters(self, [SIM_PARAMS])
        self.sim = ClosedLoopSim(self.params.config)
        self.img_pub = self.create_publisher(Image, "image", CAMERA_QOS)
        self.gt_pub = self.create_publisher(DiagnosticArray, "ground_truth", STREAM_QOS)
        self.sub = self.create_subscription(WrenchStamped, "cmd_thrust", self._on_cmd,
                                            COMMAND_QOS)
        self.frames = 0
        self.render_ms = 0.0
        self._last_t = None
        self.timer = self.create_timer(1.0 / self.params.config.fps, self._on_timer)
        self.get_logger().info(f"sim ready: SYNTHETIC scene {self.params.config.scene!r} at "
                               f"{self.params.config.fps:g} fps -> {self.img_pub.topic_name}")

    def _on_params(self, cfg, changed):
        self.sim.cfg = cfg

    def _on_cmd(self, msg):
        w = msg.wrench
        vals = (w.force.x, w.force.z, w.torque.y, w.torque.z)
        if not all(math.isfinite(v) for v in vals):
            self.get_logger().warning("non-finite thrust command ignored",
                                      throttle_duration_sec=2.0)
            return
        self.sim.set_command(*vals, stamp=self.sim.t)

    def _on_timer(self):
        if not self.context.ok():
            return
        try:
            self._tick()
        except Exception:
            if self.context.ok():
                raise
            # the context went down during this tick (a signal): the publish failed

    def _tick(self):
        now = now_sec(self)
        dt = 1.0 / self.params.config.fps if self._last_t is None else now - self._last_t
        self._last_t = now
        if dt < 0:
            self.get_logger().info("clock went backwards: simulator time continues")
            dt = 0.0
        self.sim.step(min(dt, 1.0))
        t0 = time.perf_counter()
        img, truth = self.sim.render()
        self.render_ms = (time.perf_counter() - t0) * 1e3
        header = self.get_clock().now().to_msg()
        msg = im.numpy_to_image(img, "bgr8")
        msg.header.stamp = header
        msg.header.frame_id = "camera"
        self.img_pub.publish(msg)
        self.gt_pub.publish(truth_message(truth, msg.header))
        self.frames += 1


def main(args=None):
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
