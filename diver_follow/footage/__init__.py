"""SYNTHETIC dive footage with ground truth (generated, not filmed).

Scenes imitate the pool and open-ocean footage of Sattar & Dudek's diver-following work
(768x576, ~10 fps, lossy compression): a scuba diver with a 1-2 Hz flutter kick, lane
markers, caustics, haze, particles, camera shake, and negatives without a diver; and what
filmed dive clips show: a close diver cut by the edges of a following hand-held camera,
slow kicks, freedivers with long fins or a monofin, backlit silhouettes, fish schools
over a reef, dolphins, camera shake inside the kick band.
"""

from .camera import Camera, CameraPose
from .render import World, render_scene
from .catalogue import SCENES, get_scene
from .scene import (
    BoxObject,
    BubbleStream,
    CameraPath,
    DiveLine,
    DiverSpec,
    Dolphin,
    FishSchool,
    HullShadow,
    Kelp,
    SceneSpec,
    WaterSpec,
)
from .sheets import contact_sheet, make_default_bags
from .truth import (
    CSV_HEADER,
    DIRECTIONS,
    DiverTruth,
    Frame,
    FrameTruth,
    read_truth_csv,
    write_truth_csv,
)

__all__ = [
    "CSV_HEADER",
    "DIRECTIONS",
    "SCENES",
    "BoxObject",
    "BubbleStream",
    "Camera",
    "CameraPath",
    "CameraPose",
    "DiveLine",
    "DiverSpec",
    "Dolphin",
    "DiverTruth",
    "FishSchool",
    "Frame",
    "FrameTruth",
    "HullShadow",
    "Kelp",
    "SceneSpec",
    "WaterSpec",
    "World",
    "contact_sheet",
    "get_scene",
    "make_default_bags",
    "read_truth_csv",
    "render_scene",
    "write_truth_csv",
]
