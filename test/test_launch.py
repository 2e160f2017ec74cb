"""launch/diver_follow.launch.py: checked by its source always, and by building the
launch description where launch_ros is importable (a real Jazzy install)."""

import ast
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / "launch" / "diver_follow.launch.py"


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


def _kw(call, key):
    for k in call.keywords:
        if k.arg == key:
            return k.value
    return None


def test_launch_file_declares_the_arguments_and_the_nodes():
    tree = ast.parse(LAUNCH.read_text())
    args = {c.args[0].value for c in _calls(tree, "DeclareLaunchArgument")}
    assert {"params_file", "camera_topic", "use_sim_time", "source", "input"} <= args
    nodes = {_kw(c, "executable").value for c in _calls(tree, "Node")}
    assert nodes == {"detector", "tracker", "servo", "sim"}
    for c in _calls(tree, "Node"):
        assert _kw(c, "package").value == "diver_follow"
        assert _kw(c, "parameters") is not None  # the YAML and use_sim_time go to every node
    assert "diver_follow.yaml" in LAUNCH.read_text()


def test_launch_file_is_installed():
    setup = (ROOT / "setup.py").read_text()
    assert "'/launch'" in setup and "*.launch.py" in setup


@pytest.mark.skipif(importlib.util.find_spec("launch_ros") is None,
                    reason="launch_ros is not on PyPI; runs on a real Jazzy install")
def test_launch_description_builds():
    spec = importlib.util.spec_from_file_location("dfl", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    names = [getattr(e, "name", None) for e in ld.entities]
    assert "camera_topic" in names


def test_enabled_at_start_argument_defaults_on_for_the_sim_only():
    """Issue 15.5: `source:=sim` starts the servo enabled, a real robot does not."""
    tree = ast.parse(LAUNCH.read_text())
    decl = [c for c in _calls(tree, "DeclareLaunchArgument")
            if c.args[0].value == "enabled_at_start"]
    assert len(decl) == 1
    default = ast.unparse(_kw(decl[0], "default_value"))
    assert "'true' if '" in default and "== 'sim' else 'false'" in default
    assert "LaunchConfiguration('source')" in default
    servo = next(c for c in _calls(tree, "Node") if _kw(c, "executable").value == "servo")
    params = ast.unparse(_kw(servo, "parameters"))
    assert "'enabled_at_start'" in params and "value_type=bool" in params
    # and the servo reads it: a start-up (read-only) parameter of its table
    from diver_follow.control import SERVO_PARAMS

    spec = next(s for s in SERVO_PARAMS if s.name == "enabled_at_start")
    assert spec.default is False and spec.read_only
