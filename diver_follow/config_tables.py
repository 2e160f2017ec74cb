"""Every node's parameter table in one ROS-free place: the node's own rows plus its core's.

``render_yaml()`` prints ``config/diver_follow.yaml`` (a comment with meaning, unit, range
and default on every key); a test keeps the committed file equal to it, so the YAML always
mirrors the tables. ``check_file(path)`` validates a user's parameter file with the same
rules the nodes apply, naming the node and key of any bad value.
"""

from __future__ import annotations

from dataclasses import dataclass

from diver_follow.params import ParamError, ParamSpec, build_config, flatten, yaml_block

DETECTOR_NODE_PARAMS = [
    ParamSpec("input", "raw", "which camera topic to read: raw = 'image' (sensor_msgs/Image), "
              "compressed = 'image/compressed' (sensor_msgs/CompressedImage)",
              choices=("raw", "compressed"), read_only=True),
    ParamSpec("queue_depth", 2, "frames held while the detector is busy; when full the oldest "
              "is dropped (and counted)", "frames", 1, 100),
    ParamSpec("publish_debug_image", False, "publish diver/debug_image: the frame with the "
              "trajectories coloured by score and the best candidate marked"),
    ParamSpec("reference_file", "", "reference amplitude spectrum YAML for the Bhattacharyya "
              "score; empty = the default shipped in config/reference_spectrum.yaml"),
]


@dataclass(frozen=True)
class DetectorNodeConfig:
    input: str
    queue_depth: int
    publish_debug_image: bool
    reference_file: str


TRACKER_NODE_PARAMS = [
    ParamSpec("publish_rate", 20.0, "rate of the predict-only timer that keeps the estimate "
              "and state coming when spectra stop", "Hz", 1.0, 200.0),
    ParamSpec("frame_id", "", "frame_id for outputs when none came with the spectra "
              "(timer outputs before any spectra)"),
]


@dataclass(frozen=True)
class TrackerNodeConfig:
    publish_rate: float
    frame_id: str


SERVO_NODE_PARAMS = [
    ParamSpec("frame_id", "base_link", "frame_id of cmd_thrust (the vehicle body frame)"),
]


@dataclass(frozen=True)
class ServoNodeConfig:
    frame_id: str


def node_tables() -> dict[str, list[tuple[list[ParamSpec], type]]]:
    """node name -> [(specs, config class), ...] (node glue first, then the core)."""
    from diver_follow.control import SERVO_PARAMS, ServoConfig
    from diver_follow.detector import DETECTOR_PARAMS, DetectorConfig
    from diver_follow.tracking import TRACKER_PARAMS, TrackerConfig

    tables = {
        "detector": [(DETECTOR_NODE_PARAMS, DetectorNodeConfig),
                     (DETECTOR_PARAMS, DetectorConfig)],
        "tracker": [(TRACKER_NODE_PARAMS, TrackerNodeConfig), (TRACKER_PARAMS, TrackerConfig)],
        "servo": [(SERVO_NODE_PARAMS, ServoNodeConfig), (SERVO_PARAMS, ServoConfig)],
    }
    try:
        from diver_follow.footage.simcore import SIM_PARAMS, SimConfig

        tables["sim"] = [(SIM_PARAMS, SimConfig)]
    except ImportError:
        pass
    return tables


# The keys an operator tunes, per node, in the YAML's first section; the rest are advanced.
OPERATOR_KEYS: dict[str, tuple[str, ...]] = {
    "detector": ("input", "publish_debug_image", "work_width", "window_s",
                 "band_lo_hz", "band_hi_hz", "scoring", "min_amplitude",
                 "map_threshold", "max_candidates", "ego_motion"),
    "tracker": ("publish_rate", "frame_id", "state_model", "meas_noise_px", "max_speed_px_s",
                "gate_chi2", "confirm_hits", "predict_timeout", "lost_timeout",
                "forget_timeout", "reacquire_min_similarity"),
    "servo": ("enabled_at_start", "vertical_axis", "setpoint_x", "setpoint_y",
              "surge_setpoint", "stale_timeout", "ramp_down_time", "yaw.kp", "yaw.ki",
              "yaw.kd", "heave.kp", "heave.ki", "heave.kd", "surge.kp", "surge.ki"),
    "sim": ("scene", "seed", "fps", "width", "height", "max_yaw_rate", "max_pitch_rate",
            "max_heave_speed", "max_surge_speed", "command_timeout"),
}

HEADER = """\
# diver_follow parameters, per node: the keys an operator tunes (meaning; unit; range), then
# the advanced ones; every key is described by `ros2 param describe /<node> <key>`. Generated
# by `diver-follow params` from the tables in the code (a test keeps them equal). Dotted names
# (`yaw.kp`) may also be nested (`yaw: {kp: 1.2}`). Write floats with a decimal point.
"""


def render_yaml() -> str:
    out = [HEADER]
    for node, tables in node_tables().items():
        specs = [s for t, _ in tables for s in t]
        out.append(yaml_block(node, specs, OPERATOR_KEYS.get(node, ())))
    return "\n".join(out)


def check_file(path) -> None:
    """Validate a parameter YAML as the nodes would read it; raise ParamError naming the
    node and key. Refused: a missing, empty or invalid file; a top-level key that names
    none of our nodes (with the nearest name); a node block without ``ros__parameters``; an
    unknown key (with the nearest name); a bad value. Node keys may carry a namespace
    (``/servo``, ``/ns/servo``, as ``ros2 param dump`` writes them) or be ``/**``; the
    standard rclpy keys (``use_sim_time``, ``start_type_description_service``,
    ``qos_overrides``) are accepted."""
    import difflib
    from pathlib import Path

    import yaml

    from diver_follow.params import unknown_key_text, unknown_keys

    p = Path(path)
    if not p.is_file():
        raise ParamError(f"parameter file {str(p)!r} does not exist")
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ParamError(f"parameter file {str(p)!r} is not valid YAML: {exc}") from None
    if doc is None or doc == {}:
        raise ParamError(f"parameter file {str(p)!r} is empty: expected one block per node "
                         "(e.g. 'servo:' with 'ros__parameters:' under it)")
    if not isinstance(doc, dict):
        raise ParamError(f"parameter file {str(p)!r}: the top level must map node names to "
                         f"blocks, got a {type(doc).__name__}")
    tables = node_tables()
    for key, block in doc.items():
        key = str(key)
        node = key if key == "/**" else key.rstrip("/").rsplit("/", 1)[-1]
        if node != "/**" and node not in tables:
            near = difflib.get_close_matches(node, list(tables), n=1, cutoff=0.6)
            raise ParamError(f"{key!r} is not one of our nodes ({', '.join(tables)})"
                             + (f": did you mean {near[0]!r}?" if near else ""))
        if not isinstance(block, dict) or "ros__parameters" not in block:
            raise ParamError(f"{key}: no 'ros__parameters' block under the node name "
                             "(write 'ros__parameters:' and indent the keys under it)")
        values = block["ros__parameters"]
        if values is None:
            values = {}
        if not isinstance(values, dict):
            raise ParamError(f"{key}.ros__parameters must be a mapping of names to values")
        values = flatten(values)  # yaw: {kp: ..} -> yaw.kp, as rclpy reads it
        targets = list(tables) if node == "/**" else [node]
        known = {s.name for n in targets for t, _ in tables[n] for s in t}
        unknown = unknown_keys(values, known)
        if unknown:
            raise ParamError(f"{node}: " + "; ".join(unknown_key_text(k, n) for k, n in unknown))
        for n in targets:
            for specs, cls in tables[n]:
                names = {s.name for s in specs}
                try:
                    build_config(cls, specs, {k: v for k, v in values.items() if k in names})
                except ParamError as exc:
                    raise ParamError(f"{n}.{exc}") from None
