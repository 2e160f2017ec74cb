"""config/diver_follow.yaml mirrors the parameter tables, and bad files are named."""

from pathlib import Path

import pytest

from diver_follow.config_tables import check_file, node_tables, render_yaml
from diver_follow.params import ParamError

ROOT = Path(__file__).resolve().parent.parent
YAML = ROOT / "config" / "diver_follow.yaml"


def test_committed_yaml_equals_the_tables():
    assert YAML.read_text() == render_yaml(), (
        "config/diver_follow.yaml is out of date: run `diver-follow params > "
        "config/diver_follow.yaml`")


def test_every_key_has_a_comment_and_every_table_loads():
    import yaml

    doc = yaml.safe_load(YAML.read_text())
    tables = node_tables()
    assert set(doc) == set(tables)
    for node, tabs in tables.items():
        keys = set(doc[node]["ros__parameters"])
        assert keys == {s.name for t, _ in tabs for s in t}
    lines = YAML.read_text().splitlines()
    for i, ln in enumerate(lines):
        if ln.startswith("    ") and not ln.strip().startswith("#") and ":" in ln:
            assert lines[i - 1].strip().startswith("#"), f"no comment above {ln.strip()}"
    check_file(YAML)


def test_check_file_names_node_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("servo:\n  ros__parameters:\n    yaw_kp: fast\n")
    with pytest.raises(ParamError, match=r"servo\.yaw_kp: expected a number"):
        check_file(bad)
    bad.write_text("tracker:\n  ros__parameters:\n    no_such_key: 1\n")
    with pytest.raises(ParamError, match="tracker: unknown parameter"):
        check_file(bad)
    bad.write_text("servo: [unclosed\n")
    with pytest.raises(ParamError, match="not valid YAML"):
        check_file(bad)
    with pytest.raises(ParamError, match="does not exist"):
        check_file(tmp_path / "missing.yaml")
