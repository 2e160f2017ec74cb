"""Issue 15.8: `rosdep install --from-paths src` resolves every key in package.xml, so
package.xml uses only keys that exist in rosdistro (the list in test/fixtures)."""

import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEPEND_TAGS = ("depend", "build_depend", "build_export_depend", "exec_depend",
               "test_depend", "buildtool_depend", "doc_depend")


def known_keys() -> set[str]:
    text = (ROOT / "test" / "fixtures" / "rosdistro_keys.txt").read_text()
    return {ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")}


def package_keys() -> list[str]:
    root = ET.parse(ROOT / "package.xml").getroot()
    return [el.text.strip() for tag in DEPEND_TAGS for el in root.iter(tag)]


def test_every_package_xml_key_exists_in_rosdistro():
    keys = package_keys()
    assert keys and len(keys) == len(set(keys)), "a key is listed twice"
    unknown = sorted(set(keys) - known_keys())
    assert not unknown, f"not rosdep keys in rosdistro: {unknown}"


def test_the_runtime_python_dependencies_have_a_key_or_a_documented_pip_route():
    keys = set(package_keys())
    assert {"python3-numpy", "python3-opencv", "python3-yaml", "python3-filterpy-pip"} <= keys
    readme = (ROOT / "README.md").read_text()
    assert "pip install rosbags" in readme  # no rosdep key exists for it
