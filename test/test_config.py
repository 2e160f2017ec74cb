"""config/diver_follow.yaml mirrors the parameter tables, and bad files are named."""

from pathlib import Path

import pytest

from diver_follow.config_tables import (OPERATOR_KEYS, check_file, node_tables, render_markdown,
                                       render_yaml)
from diver_follow.params import ParamError, flatten

ROOT = Path(__file__).resolve().parent.parent
YAML = ROOT / "config" / "diver_follow.yaml"


def test_committed_yaml_equals_the_tables():
    assert YAML.read_text() == render_yaml(), (
        "config/diver_follow.yaml is out of date: run `diver-follow params > "
        "config/diver_follow.yaml`")


def test_committed_parameter_doc_equals_the_tables():
    doc = ROOT / "docs" / "parameters.md"
    assert doc.read_text() == render_markdown(), (
        "docs/parameters.md is out of date: run `diver-follow params --markdown > "
        "docs/parameters.md`")
    for tabs in node_tables().values():
        for specs, _ in tabs:
            for s in specs:
                assert f"`{s.name}`" in doc.read_text(), s.name


def test_every_key_has_a_comment_and_every_table_loads():
    import yaml

    doc = yaml.safe_load(YAML.read_text())
    tables = node_tables()
    assert set(doc) == set(tables)
    for node, tabs in tables.items():
        keys = set(flatten(doc[node]["ros__parameters"]))
        assert keys == {s.name for t, _ in tabs for s in t}
        assert 10 <= len(OPERATOR_KEYS[node]) <= 15, node
    lines = YAML.read_text().splitlines()
    assert len(lines) <= 220                        # issue 13: at most half of 438 lines
    node, advanced = None, False
    for i, ln in enumerate(lines):
        if ln and not ln.startswith(" "):
            node, advanced = ln.rstrip(":"), False
        elif ln.strip().startswith("# ---- advanced"):
            advanced = True
        elif ln.startswith("    ") and not ln.strip().startswith("#"):
            key = ln.split(":")[0].strip()
            # the operator keys first, each under its comment; the others under the heading
            assert advanced == (key not in OPERATOR_KEYS[node]), f"{node}.{key}"
            if not advanced:
                assert lines[i - 1].strip().startswith("#"), f"no comment above {key}"
    check_file(YAML)


def test_check_file_names_node_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("servo:\n  ros__parameters:\n    yaw.kp: fast\n")
    with pytest.raises(ParamError, match=r"servo\.yaw\.kp: expected a number"):
        check_file(bad)
    bad.write_text("servo:\n  ros__parameters:\n    yaw:\n      kp: fast\n")   # nested
    with pytest.raises(ParamError, match=r"servo\.yaw\.kp: expected a number"):
        check_file(bad)
    bad.write_text("servo:\n  ros__parameters:\n    surge:\n      u_min: 0.4\n"
                   "      u_max: 0.1\n")                             # a cross-field rule
    with pytest.raises(ParamError, match=r"servo\.surge\.u_min \(0\.4\) must be < "
                                         r"surge\.u_max"):
        check_file(bad)
    bad.write_text("tracker:\n  ros__parameters:\n    no_such_key: 1\n")
    with pytest.raises(ParamError, match="tracker: unknown parameter"):
        check_file(bad)
    bad.write_text("servo: [unclosed\n")
    with pytest.raises(ParamError, match="not valid YAML"):
        check_file(bad)
    with pytest.raises(ParamError, match="does not exist"):
        check_file(tmp_path / "missing.yaml")


def test_check_file_rejects_a_misspelt_node_an_empty_file_and_a_bare_block(tmp_path):
    """Issue 15.13: three files `params --check` used to pass."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("detecter:\n  ros__parameters:\n    queue_depth: 2\n")
    with pytest.raises(ParamError, match="'detecter' is not one of our nodes.*'detector'"):
        check_file(bad)
    bad.write_text("")
    with pytest.raises(ParamError, match="is empty"):
        check_file(bad)
    bad.write_text("# only a comment\n")
    with pytest.raises(ParamError, match="is empty"):
        check_file(bad)
    bad.write_text("servo:\n  yaw.kp: 1.0\n")
    with pytest.raises(ParamError, match="servo: no 'ros__parameters' block"):
        check_file(bad)
    bad.write_text("servo:\n  ros__parameters:\n    yaw.kpp: 1.0\n")
    with pytest.raises(ParamError, match=r"servo: unknown parameter 'yaw\.kpp'.*'yaw\.kp'"):
        check_file(bad)
    bad.write_text("servo:\n  ros__parameters:\n    yw:\n      kp: 1.0\n")   # nested
    with pytest.raises(ParamError, match=r"servo: unknown parameter 'yw\.kp'.*'yaw\.kp'"):
        check_file(bad)


def _dump(node) -> dict:
    """What `ros2 param dump /<node>` writes: every parameter, dotted names nested."""
    params: dict = {}
    for name, p in sorted(node._parameters.items()):
        d = params
        *path, leaf = name.split(".")
        for part in path:
            d = d.setdefault(part, {})
        d[leaf] = list(p.value) if isinstance(p.value, (list, tuple)) or (
            hasattr(p.value, "tolist")) else p.value
    return {f"/{node.get_name()}": {"ros__parameters": params}}


def test_check_file_accepts_an_untouched_param_dump(ros_context, tmp_path):
    """Issue 15.13: a dump of the running servo and tracker (with use_sim_time,
    start_type_description_service) passes the check."""
    import yaml

    from diver_follow.nodes.servo import ServoNode
    from diver_follow.nodes.tracker import TrackerNode

    for cls in (ServoNode, TrackerNode):
        node = cls(context=ros_context)
        try:
            doc = _dump(node)
        finally:
            node.destroy_node()
        params = next(iter(doc.values()))["ros__parameters"]
        assert "use_sim_time" in params and "start_type_description_service" in params
        f = tmp_path / "dump.yaml"
        f.write_text(yaml.safe_dump(doc))
        check_file(f)
