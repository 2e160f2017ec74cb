"""``python -m diver_follow.tools.bench``: see ``run.main``."""

import sys

from diver_follow.tools.bench.run import main

if __name__ == "__main__":
    sys.exit(main())
