"""Parameter tables: validation rules (pure) and the binding on a real rclpy node."""

from dataclasses import dataclass

import pytest

from diver_follow.params import (ParamBinding, ParamError, ParamSpec, build_config,
                                 config_class, param_value, prefixed, validate_value,
                                 yaml_block)

SPECS = [
    ParamSpec("kp", 1.0, "proportional gain", "1/px", 0.0, 10.0),
    ParamSpec("u_min", -1.0, "lower output clamp", "", -1.0, 1.0),
    ParamSpec("u_max", 1.0, "upper output clamp", "", -1.0, 1.0),
    ParamSpec("depth", 2, "queue depth", "frames", 1, 50),
    ParamSpec("mode", "ratio", "scoring mode", choices=("ratio", "bhattacharyya")),
    ParamSpec("enabled", False, "enable at start"),
    ParamSpec("band", [1.0, 2.0], "kick band", "Hz", 0.05, 20.0, length=2),
    ParamSpec("frame", "cam", "frame id", read_only=True),
]


@dataclass(frozen=True)
class Cfg:
    kp: float
    u_min: float
    u_max: float
    depth: int
    mode: str
    enabled: bool
    band: tuple
    frame: str

    def check(self):
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min ({self.u_min}) must be below u_max ({self.u_max})")


def test_validate_value_types_and_ranges():
    kp = SPECS[0]
    assert validate_value(kp, 1) == 1.0 and isinstance(validate_value(kp, 1), float)
    with pytest.raises(ParamError, match="kp: expected a number"):
        validate_value(kp, "fast")
    with pytest.raises(ParamError, match="kp: expected a number"):
        validate_value(kp, True)
    with pytest.raises(ParamError, match="above the maximum 10"):
        validate_value(kp, 11.0)
    with pytest.raises(ParamError, match="finite"):
        validate_value(kp, float("nan"))
    with pytest.raises(ParamError, match="depth: expected an integer"):
        validate_value(SPECS[3], 2.5)
    with pytest.raises(ParamError, match="not one of"):
        validate_value(SPECS[4], "magic")
    with pytest.raises(ParamError, match="expected 2 values"):
        validate_value(SPECS[6], [1.0])
    with pytest.raises(ParamError, match=r"band\[1\]: 99.0 is above"):
        validate_value(SPECS[6], [1.0, 99.0])


def test_build_config_cross_field_and_unknown():
    cfg = build_config(Cfg, SPECS, {"kp": 2})
    assert cfg.kp == 2.0 and cfg.band == (1.0, 2.0)
    with pytest.raises(ParamError, match="u_min .* must be below u_max"):
        build_config(Cfg, SPECS, {"u_min": 0.5, "u_max": 0.2})
    with pytest.raises(ParamError, match="unknown parameter"):
        build_config(Cfg, SPECS, {"kq": 1.0})


def test_yaml_block_operator_keys_commented_the_rest_advanced():
    text = yaml_block("servo", SPECS, operator=("kp", "frame"))
    lines = text.splitlines()
    assert lines[2:] == [
        "    # proportional gain; 1/px; [0, 10]", "    kp: 1.0",
        "    # frame id; start-up only", '    frame: "cam"',
        "    # ---- advanced ----", "    u_min: -1.0", "    u_max: 1.0", "    depth: 2",
        '    mode: "ratio"', "    enabled: false", "    band: [1.0, 2.0]"]
    with pytest.raises(ValueError, match="operator keys not in the table: kq"):
        yaml_block("servo", SPECS, operator=("kq",))


@dataclass(frozen=True)
class Gains:
    kp: float = 0.0
    u_min: float = -1.0


def test_prefixed_groups_build_nested_configs():
    """One table reused per group with dotted names (``yaw.kp``), read into a nested field."""
    gains = [SPECS[0], SPECS[1]]
    specs = (prefixed("yaw", gains, "yaw axis", kp=2.0) + prefixed("heave", gains)
             + [SPECS[3]])
    assert [s.name for s in specs] == ["yaw.kp", "yaw.u_min", "heave.kp", "heave.u_min",
                                       "depth"]
    assert specs[0].description == "yaw axis: proportional gain" and specs[0].default == 2.0
    Nested = config_class("Nested", specs, __name__, groups={"yaw": Gains, "heave": Gains})
    assert Nested().yaw == Gains(2.0, -1.0) and Nested().heave == Gains(1.0, -1.0)
    cfg = build_config(Nested, specs, {"yaw.kp": 3, "heave": {"u_min": -0.5}})
    assert cfg.yaw == Gains(3.0, -1.0) and cfg.heave == Gains(1.0, -0.5) and cfg.depth == 2
    assert param_value(cfg, "heave.u_min") == -0.5
    with pytest.raises(ParamError, match=r"yaw\.kp: 11\.0 is above the maximum 10"):
        build_config(Nested, specs, {"yaw": {"kp": 11.0}})
    with pytest.raises(ParamError, match=r"unknown parameter\(s\): yaw\.kq"):
        build_config(Nested, specs, {"yaw.kq": 1.0})
    with pytest.raises(TypeError, match="do not match the fields of Gains"):
        config_class("Bad", prefixed("yaw", SPECS[:3]), __name__, groups={"yaw": Gains})
    with pytest.raises(TypeError, match="no row named kq"):
        prefixed("yaw", gains, kq=1.0)


def _node(ros_context, name="params_test", overrides=None):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    ovr = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
    return Node(name, context=ros_context, parameter_overrides=ovr)


def test_binding_live_update_and_rejection(ros_context):
    from rclpy.parameter import Parameter

    seen = []
    node = _node(ros_context)
    try:
        b = ParamBinding(node, SPECS, Cfg, on_change=lambda cfg, names: seen.append(names))
        assert b.config.kp == 1.0
        # valid: takes effect at once, no restart
        r = node.set_parameters([Parameter("kp", value=3.5)])[0]
        assert r.successful and b.config.kp == 3.5 and seen == [{"kp"}]
        # out of range: rejected with a reason, config unchanged
        r = node.set_parameters([Parameter("kp", value=50.0)])[0]
        assert not r.successful and "kp" in r.reason
        assert b.config.kp == 3.5
        # cross-field rule: both sides named in the reason
        r = node.set_parameters_atomically([Parameter("u_min", value=0.9),
                                            Parameter("u_max", value=0.1)])
        assert not r.successful and "u_min" in r.reason and "u_max" in r.reason
        assert b.config.u_min == -1.0 and node.get_parameter("u_min").value == -1.0
        # read-only
        r = node.set_parameters([Parameter("frame", value="x")])[0]
        assert not r.successful
        # wrong type
        r = node.set_parameters([Parameter("mode", value=3)])[0]
        assert not r.successful and "mode: expected a string" in r.reason
        # an integer for a float is fine live too (`ros2 param set servo kp 2`)
        r = node.set_parameters([Parameter("kp", value=2)])[0]
        assert r.successful and b.config.kp == 2.0 and isinstance(b.config.kp, float)
        assert node.get_parameter("kp").value == 2.0
    finally:
        node.destroy_node()


def test_binding_reason_from_our_rules(ros_context):
    from rclpy.parameter import Parameter

    node = _node(ros_context, "reason_test")
    try:
        ParamBinding(node, SPECS, Cfg)
        # one at a time: the second half of an inverted pair is refused by the rule
        r = node.set_parameters([Parameter("u_max", value=-1.0)])[0]
        assert not r.successful and "must be below u_max" in r.reason
    finally:
        node.destroy_node()


def test_binding_start_up_overrides(ros_context):
    node = _node(ros_context, "ovr_ok", {"kp": 2, "depth": 7})  # int for a float: accepted
    try:
        b = ParamBinding(node, SPECS, Cfg)
        assert b.config.kp == 2.0 and b.config.depth == 7
        assert node.get_parameter("kp").value == 2.0
    finally:
        node.destroy_node()
    node = _node(ros_context, "ovr_bad", {"depth": "deep"})
    try:
        with pytest.raises(ParamError, match=r"ovr_bad\.depth: expected an integer"):
            ParamBinding(node, SPECS, Cfg)
    finally:
        node.destroy_node()


def test_integer_for_a_double_keeps_the_declared_type(ros_context, executor, spin):
    """Issue 15.12: `ros2 param set /servo yaw.kp 1` (an INTEGER over the set_parameters
    service) is stored as the DOUBLE 1.0: describe still says double, a dump writes 1.0."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
    from rclpy.node import Node

    from diver_follow.nodes.servo import ServoNode

    servo = ServoNode(context=ros_context)
    cli_node = Node("param_cli", context=ros_context)
    executor.add_node(servo)
    executor.add_node(cli_node)

    def call(srv_type, name, request):
        cli = cli_node.create_client(srv_type, f"/servo/{name}")
        assert spin(executor, cli.service_is_ready, 5)
        fut = cli.call_async(request)
        assert spin(executor, fut.done, 5)
        return fut.result()

    req = SetParameters.Request(parameters=[ParameterMsg(
        name="yaw.kp", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                            integer_value=1))])
    assert call(SetParameters, "set_parameters", req).results[0].successful
    got = call(GetParameters, "get_parameters", GetParameters.Request(names=["yaw.kp"]))
    assert got.values[0].type == ParameterType.PARAMETER_DOUBLE
    assert got.values[0].double_value == 1.0
    desc = call(DescribeParameters, "describe_parameters",
                DescribeParameters.Request(names=["yaw.kp"]))
    assert desc.descriptors[0].type == ParameterType.PARAMETER_DOUBLE
    assert servo.core_params.config.yaw.kp == 1.0
    assert isinstance(servo.core_params.config.yaw.kp, float)
    # a string is still refused with the reason, and the type stays double
    req.parameters[0].value = ParameterValue(type=ParameterType.PARAMETER_STRING,
                                             string_value="fast")
    r = call(SetParameters, "set_parameters", req).results[0]
    assert not r.successful and "yaw.kp: expected a number" in r.reason
    assert servo.get_parameter("yaw.kp").type_ == servo.get_parameter("yaw.kp").Type.DOUBLE


def test_unknown_keys_name_the_nearest_valid_one():
    from diver_follow.params import unknown_keys

    known = ["yaw.kp", "yaw.ki", "heave.kp", "stale_timeout"]
    keys = ["yaw.kpp", "stale_timout", "use_sim_time", "start_type_description_service",
            "qos_overrides./parameter_events.publisher.depth", "zzz", "yaw.kp"]
    assert unknown_keys(keys, known) == [("stale_timout", "stale_timeout"),
                                         ("yaw.kpp", "yaw.kp"), ("zzz", None)]


def test_two_tables_on_one_node_change_together_or_not_at_all(ros_context):
    """Two tables on one node: a set refused by either changes neither. A core that
    refuses its part in ``on_change`` after the other table's part was applied has that
    part put back (its ``on_change`` called with the values before)."""
    from rclpy.parameter import Parameter

    node_specs = [ParamSpec("rate", 10.0, "publish rate", "Hz", 0.1, 100.0)]

    @dataclass(frozen=True)
    class NodeCfg:
        rate: float

    applied = []
    node = _node(ros_context, "two_tables")
    try:
        glue = ParamBinding(node, node_specs, NodeCfg,
                            on_change=lambda cfg, names: applied.append(("glue", cfg.rate)))

        def core_change(cfg, names):
            if cfg.kp == 7.0:
                raise ValueError("kp 7 is refused by the core")
            applied.append(("core", cfg.kp))

        core = ParamBinding(node, SPECS, Cfg, on_change=core_change)
        # refused by the glue's rules: the core's valid part does not land either
        r = node.set_parameters_atomically([Parameter("kp", value=3.0),
                                            Parameter("rate", value=500.0)])
        assert not r.successful and "rate" in r.reason
        assert core.config.kp == 1.0 and applied == []
        assert node.get_parameter("kp").value == 1.0
        # refused by the core after the glue's part was applied: the glue is put back
        r = node.set_parameters_atomically([Parameter("rate", value=20.0),
                                            Parameter("kp", value=7.0)])
        assert not r.successful and "refused by the core" in r.reason
        assert glue.config.rate == 10.0 and core.config.kp == 1.0
        assert applied == [("glue", 20.0), ("glue", 10.0)]
        assert node.get_parameter("rate").value == 10.0
        # both valid: both land
        r = node.set_parameters_atomically([Parameter("rate", value=20.0),
                                            Parameter("kp", value=3.0)])
        assert r.successful and glue.config.rate == 20.0 and core.config.kp == 3.0
    finally:
        node.destroy_node()
