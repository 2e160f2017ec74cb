"""Closed-loop simulator: the camera pose integrates thrust commands (core), and the node
publishes images and ground truth with matching stamps and obeys cmd_thrust."""

import math

import pytest

from diver_follow.footage.simcore import SIM_PARAMS, ClosedLoopSim, SimConfig
from diver_follow.params import ParamError, build_config


def small(**kw):
    return build_config(SimConfig, SIM_PARAMS, dict(width=192, height=144, **kw))


def test_commands_move_the_camera_with_the_documented_signs():
    sim = ClosedLoopSim(small())
    yaw0, y0 = sim.pose.yaw, sim.pose.y
    for _ in range(20):
        sim.set_command(surge=0.0, heave=-1.0, pitch=0.0, yaw=-1.0, stamp=sim.t)
        sim.step(0.1)
    # torque.z < 0 turns right (CameraPose yaw grows), force.z < 0 goes down (depth grows)
    assert sim.pose.yaw > yaw0 + 0.3
    assert sim.pose.y > y0 + 0.2
    img, truth = sim.render()
    assert img.shape == (144, 192, 3)


def test_stale_command_counts_as_zero():
    sim = ClosedLoopSim(small(command_timeout=0.2))
    sim.set_command(0.0, 0.0, 0.0, -1.0, stamp=sim.t)
    for _ in range(50):
        sim.step(0.1)  # no new command: after 0.2 s the vehicle coasts to rest
    assert abs(sim.rates["yaw"]) < 1e-3


def test_following_turn_keeps_a_crossing_diver_nearer_the_centre():
    """Open loop (no command) the pool_across diver drifts off centre; a crude
    proportional yaw on the ground truth keeps it nearer: the plant closes the loop."""
    def run(follow):
        sim = ClosedLoopSim(small())
        errs = []
        for _ in range(120):
            img, truth = sim.render()
            if truth.divers:
                ex = (truth.divers[0].centre[0] - 96) / 96
                errs.append(abs(ex))
                if follow:
                    sim.set_command(0.0, 0.0, 0.0, max(-1.0, min(1.0, -2.0 * ex)), sim.t)
            sim.step(0.1)
        return errs

    open_loop, closed = run(False), run(True)
    assert closed and sum(closed[-20:]) / 20 < 0.5 * (sum(open_loop[-20:]) / 20
                                                      if len(open_loop) >= 20 else 1.0)


def test_unknown_scene_is_rejected():
    with pytest.raises(ParamError, match="scene"):
        small(scene="moon_base")


def test_sim_node_publishes_and_obeys(ros_context, executor, spin):
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image

    from diver_follow.nodes.common import CAMERA_QOS, COMMAND_QOS, STREAM_QOS
    from diver_follow.nodes.sim import SimNode

    node = SimNode(context=ros_context, parameter_overrides=[
        Parameter("width", value=192), Parameter("height", value=144),
        Parameter("fps", value=20.0)])
    io = Node("sim_test_io", context=ros_context)
    imgs, gts = [], []
    io.create_subscription(Image, "image", imgs.append, CAMERA_QOS)
    io.create_subscription(DiagnosticArray, "ground_truth", gts.append, STREAM_QOS)
    cmd = io.create_publisher(WrenchStamped, "cmd_thrust", COMMAND_QOS)
    executor.add_node(node)
    executor.add_node(io)
    assert spin(executor, lambda: len(imgs) >= 5 and len(gts) >= 5, 10)
    assert imgs[0].width == 192 and imgs[0].encoding == "bgr8"
    assert {(m.header.stamp.sec, m.header.stamp.nanosec) for m in imgs[:5]} <= {
        (m.header.stamp.sec, m.header.stamp.nanosec) for m in gts}
    yaw0 = node.sim.pose.yaw
    w = WrenchStamped()
    w.wrench.torque.z = -1.0
    for _ in range(15):
        cmd.publish(w)
        spin(executor, lambda: False, 0.05)
    assert node.sim.pose.yaw > yaw0 + 0.05
    bad = WrenchStamped()
    bad.wrench.torque.z = math.nan
    cmd.publish(bad)
    spin(executor, lambda: False, 0.2)
    assert math.isfinite(node.sim.pose.yaw)
