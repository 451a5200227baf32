"""Scenes: several arms in one world frame, their fixtures and the arm–arm avoidance (issue #12)."""

from .run import SceneResult as SceneResult
from .run import arm_distances as arm_distances
from .run import fixture_distances as fixture_distances
from .run import load_scene_run as load_scene_run
from .run import save_scene_run as save_scene_run
from .run import scene_margins as scene_margins
from .run import simulate_scene as simulate_scene
from .scene import ArmView as ArmView
from .scene import Scene as Scene
from .scene import SceneArm as SceneArm
from .scene import SceneFixture as SceneFixture
from .scene import load_scene as load_scene
