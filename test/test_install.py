"""The package installs like an ament_python package: executables in lib/diver_follow,
the ament index marker and share/diver_follow/package.xml, both through a wheel install
(pip) and through colcon. No `ros2` command exists here, so the prefix is inspected."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NODES = ("detector", "tracker", "servo", "sim", "follower")


def _copy_source(dst: Path) -> Path:
    src = dst / "diver_follow"
    ignore = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__",
                                    "*.egg-info", "docs", "out")
    shutil.copytree(ROOT, src, ignore=ignore)
    return src


def _interpreter(path: Path) -> str:
    """The interpreter named on an executable's '#!' line, resolved."""
    first = path.read_text().splitlines()[0]
    assert first.startswith("#!"), first
    return os.path.realpath(first[2:].split()[0])


def _runtime_pins() -> list[str]:
    lines = (ROOT / "requirements.txt").read_text().split("# test and tooling")[0]
    return [ln.strip() for ln in lines.splitlines() if ln.strip() and not ln.startswith("#")]


def _check_prefix(prefix: Path):
    lib = prefix / "lib" / "diver_follow"
    for exe in NODES + ("diver-follow",):
        path = lib / exe
        assert path.is_file(), f"missing {path}"
        assert os.access(path, os.X_OK), f"not executable: {path}"
        # issue 15.6: the interpreter that installed the package, like a console script
        assert _interpreter(path) == os.path.realpath(sys.executable), (exe, _interpreter(path))
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / "diver_follow"
    assert marker.is_file()
    xml = prefix / "share" / "diver_follow" / "package.xml"
    assert xml.is_file() and "<name>diver_follow</name>" in xml.read_text()
    assert (prefix / "share" / "diver_follow" / "config" / "diver_follow.yaml").is_file()


def test_wheel_install_puts_executables_in_lib(tmp_path):
    src = _copy_source(tmp_path)
    prefix = tmp_path / "prefix"
    # --ignore-installed: without it pip uninstalls the venv's own copy of the package
    # while installing into the other prefix
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                    "--no-build-isolation", "--disable-pip-version-check",
                    "--ignore-installed", "--prefix", str(prefix), str(src)], check=True,
                   capture_output=True)
    # pip puts console scripts in bin/; ros2 run looks in lib/<package>
    _check_prefix_wheel(prefix)


def _check_prefix_wheel(prefix: Path):
    lib = prefix / "lib" / "diver_follow"
    for exe in NODES:
        assert (lib / exe).is_file() and os.access(lib / exe, os.X_OK), exe
        text = (lib / exe).read_text()
        assert text.startswith("#!") and f"diver_follow.nodes.{exe}" in text
        assert _interpreter(lib / exe) == os.path.realpath(sys.executable), exe
    # issue 15.9: the 'pypi' extra installs the runtime pins of requirements.txt
    meta = next(prefix.glob("lib/python*/site-packages/diver_follow-*.dist-info/METADATA"))
    extra = sorted(ln.split(":", 1)[1].split(";")[0].strip()
                   for ln in meta.read_text().splitlines()
                   if ln.startswith("Requires-Dist:") and 'extra == "pypi"' in ln)
    assert extra == sorted(_runtime_pins()) and "numpy" in " ".join(extra)
    assert (prefix / "bin" / "diver-follow").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages"
            / "diver_follow").is_file()
    assert (prefix / "share" / "diver_follow" / "package.xml").is_file()
    assert (prefix / "share" / "diver_follow" / "config" / "diver_follow.yaml").is_file()
    assert (prefix / "share" / "diver_follow" / "bags" / "pool" / "metadata.yaml").is_file()


def test_colcon_build_layout(tmp_path):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed; requirements.txt pins colcon-common-extensions")
    ws = tmp_path / "ws"
    (ws / "src").mkdir(parents=True)
    _copy_source(ws / "src")
    env = dict(os.environ, COLCON_HOME=str(tmp_path / "colcon_home"))
    r = subprocess.run([colcon, "build", "--base-paths", "src", "--event-handlers",
                        "console_direct-"], cwd=ws, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    _check_prefix(ws / "install" / "diver_follow")
