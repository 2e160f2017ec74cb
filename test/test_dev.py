"""``./dev``: set-up reinstalls the package only when the files it installs change.

Runs a copy of the checkout against a stand-in venv whose ``python`` records its
arguments instead of installing, so the test needs no network and no real venv."""

import hashlib
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PARTS = ["dev", "setup.py", "setup.cfg", "package.xml", "requirements.txt", "resource",
         "config", "launch", "scripts", "diver_follow", "bags"]


def fake_venv(venv: Path, log: Path, requirements: Path):
    (venv / "bin").mkdir(parents=True)
    py = venv / "bin" / "python"
    py.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\n')
    py.chmod(0o755)
    (venv / "bin" / "activate").write_text(f'PATH="{venv}/bin:$PATH"\n')
    # the dependencies count as installed: only the package step is under test
    digest = hashlib.sha256(requirements.read_bytes()).hexdigest()
    (venv / ".diver_follow_requirements").write_text(digest + "\n")


@pytest.mark.system
def test_dev_run_reinstalls_only_when_sources_change(tmp_path):
    tree = tmp_path / "checkout"
    tree.mkdir()
    for part in PARTS:
        src = ROOT / part
        if src.is_dir():
            shutil.copytree(src, tree / part, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, tree / part)
    venv, log = tmp_path / "venv", tmp_path / "pip.log"
    fake_venv(venv, log, tree / "requirements.txt")
    env = {"PATH": "/usr/bin:/bin", "VENV": str(venv)}

    def run():
        r = subprocess.run([str(tree / "dev"), "run", "true"], env=env, cwd=tree,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        return log.read_text().count("--force-reinstall") if log.exists() else 0

    assert run() == 1, "a fresh venv gets the package"
    assert run() == 1, "nothing changed: no reinstall"
    (tree / "diver_follow" / "tools" / "cli.py").write_text(
        (tree / "diver_follow" / "tools" / "cli.py").read_text() + "\n# changed\n")
    assert run() == 2, "a source changed: reinstalled"
    assert run() == 2
    (tree / "config" / "extra.yaml").write_text("a: 1\n")
    assert run() == 3, "a new installed file: reinstalled"
