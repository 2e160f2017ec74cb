"""Closed-loop simulator core (ROS-free): a SYNTHETIC world seen from a virtual camera
whose pose integrates the servo's thrust commands.

Vehicle model, per axis a first-order lag from the normalised command ``u`` in [-1, 1] to
a rate, integrated into the camera pose (``footage.camera.CameraPose``):

    yaw_rate'   = (-u_yaw   * max_yaw_rate   - yaw_rate)   / yaw_tau      (torque.z > 0: left)
    pitch_rate' = ( u_pitch * max_pitch_rate - pitch_rate) / pitch_tau    (torque.y > 0: down)
    heave_v'    = (-u_heave * max_heave_speed - heave_v)   / heave_tau    (force.z > 0: up)
    surge_v'    = ( u_surge * max_surge_speed - surge_v)   / surge_tau    (force.x > 0: ahead)

(FLU body axes, REP 103; the camera looks along the body's x axis.) A command older than
``command_timeout`` counts as zero, as a real thruster driver would do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from diver_follow.params import ParamSpec

SIM_PARAMS = [
    ParamSpec("scene", "pool_across", "scene of the synthetic world (diver-follow synth "
              "--list); the camera starts at the scene's scripted pose and then moves only "
              "by the thrust commands", read_only=True),
    ParamSpec("seed", 0, "random seed of the world", "", 0, 2**31 - 1, read_only=True),
    ParamSpec("fps", 10.0, "camera frame rate", "Hz", 1.0, 60.0, read_only=True),
    ParamSpec("width", 768, "image width", "px", 64, 4096, read_only=True),
    ParamSpec("height", 576, "image height", "px", 48, 4096, read_only=True),
    ParamSpec("max_yaw_rate", 0.6, "yaw rate at full torque.z", "rad/s", 0.0, 5.0),
    ParamSpec("yaw_tau", 0.4, "yaw response time constant", "s", 0.01, 10.0),
    ParamSpec("max_pitch_rate", 0.3, "pitch rate at full torque.y", "rad/s", 0.0, 5.0),
    ParamSpec("pitch_tau", 0.4, "pitch response time constant", "s", 0.01, 10.0),
    ParamSpec("max_heave_speed", 0.3, "vertical speed at full force.z", "m/s", 0.0, 5.0),
    ParamSpec("heave_tau", 0.6, "heave response time constant", "s", 0.01, 10.0),
    ParamSpec("max_surge_speed", 0.5, "forward speed at full force.x", "m/s", 0.0, 5.0),
    ParamSpec("surge_tau", 0.8, "surge response time constant", "s", 0.01, 10.0),
    ParamSpec("command_timeout", 0.5, "a thrust command older than this counts as zero", "s",
              0.01, 10.0),
]


@dataclass(frozen=True)
class SimConfig:
    scene: str
    seed: int
    fps: float
    width: int
    height: int
    max_yaw_rate: float
    yaw_tau: float
    max_pitch_rate: float
    pitch_tau: float
    max_heave_speed: float
    heave_tau: float
    max_surge_speed: float
    surge_tau: float
    command_timeout: float

    def check(self):
        from diver_follow.footage import SCENES

        if self.scene not in SCENES:
            raise ValueError(f"scene {self.scene!r} is not one of {', '.join(SCENES)}")


@dataclass
class Thrust:
    surge: float = 0.0
    heave: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    stamp: float = -math.inf


def _clip(v: float) -> float:
    return max(-1.0, min(1.0, v)) if math.isfinite(v) else 0.0


class ClosedLoopSim:
    """World + vehicle. ``set_command``, then ``step(dt)`` and ``render()`` each frame."""

    def __init__(self, cfg: SimConfig):
        from diver_follow.footage import World

        self.cfg = cfg
        self.world = World(cfg.scene, seed=cfg.seed, size=(cfg.width, cfg.height))
        self.pose = self.world.scripted_camera(0.0)
        self.rates = {"yaw": 0.0, "pitch": 0.0, "heave": 0.0, "surge": 0.0}
        self.cmd = Thrust()
        self.t = 0.0

    def set_command(self, surge: float, heave: float, pitch: float, yaw: float, stamp: float):
        self.cmd = Thrust(_clip(surge), _clip(heave), _clip(pitch), _clip(yaw), stamp)

    def step(self, dt: float):
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        c = self.cfg
        fresh = self.t - self.cmd.stamp <= c.command_timeout
        u = self.cmd if fresh else Thrust()
        targets = {"yaw": -u.yaw * c.max_yaw_rate, "pitch": u.pitch * c.max_pitch_rate,
                   "heave": -u.heave * c.max_heave_speed, "surge": u.surge * c.max_surge_speed}
        taus = {"yaw": c.yaw_tau, "pitch": c.pitch_tau, "heave": c.heave_tau,
                "surge": c.surge_tau}
        for k, target in targets.items():
            a = 1.0 - math.exp(-dt / taus[k])
            self.rates[k] += a * (target - self.rates[k])
        r = self.rates
        self.pose = self.pose.moved(forward=r["surge"] * dt, down=r["heave"] * dt,
                                    dyaw=r["yaw"] * dt, dpitch=r["pitch"] * dt)
        self.world.step(dt)
        self.t += dt

    def render(self):
        pose = replace(self.pose, y=max(0.3, self.pose.y))
        return self.world.render(pose)
