"""The ``diver-follow`` tools (``cli.main``): offline tracking and scoring, the demo, the
benchmark and the soak, the bag player and recorder. They call the public API of the
runtime (the core modules and ``diver_follow.nodes``); nothing outside this package imports
from it."""
