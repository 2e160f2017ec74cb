"""Where the tools read the shipped data and write what they make.

Shipped bags come from the installed share directory (``share/diver_follow/bags``, found
like every other installed file by ``pipeline.share_file``), so the tools work the same
from a checkout, a pip venv or a colcon install. Tools write under ``./out/<tool>`` of
the current directory unless given a path, and never inside the package; caches (the
bench's peer venv) live under the user's cache directory.
"""

from __future__ import annotations

import os
from pathlib import Path

from diver_follow.pipeline import share_file


def shipped_bag(name: str = "pool") -> Path:
    """``share/diver_follow/bags/<name>`` as installed (or from the source tree)."""
    return share_file("bags", name)


def out_dir(tool: str, given: str | Path | None = None) -> Path:
    """``given``, else ``./out/<tool>`` of the current directory; created."""
    p = Path(given) if given else Path.cwd() / "out" / tool
    p.mkdir(parents=True, exist_ok=True)
    return p


def user_cache(*parts: str) -> Path:
    """``$XDG_CACHE_HOME/diver_follow/...`` (default ``~/.cache/diver_follow/...``)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base, "diver_follow", *parts)
