"""``python -m diver_follow.tools``: the ``diver-follow`` command."""

import sys

from diver_follow.tools.cli import main

sys.exit(main())
