"""Synthetic camera frames of the crawler UGV (OpenCV + numpy, CPU only).

Main entry points: :class:`Renderer` (``render(poses, spec) -> RenderedFrame``),
:class:`SimulatedCamera` (one fixed scene for HIL runs: ``capture(T_world_ugv)``),
:class:`SceneSpec` and :func:`random_scene` (what a frame shows besides the UGV poses).
"""

from hil.render.camera import SimulatedCamera
from hil.render.renderer import RenderedFrame, Renderer, UgvTruth
from hil.render.sampling import jitter_camera, random_scene
from hil.render.spec import Light, Marking, Photometric, SceneSpec
from hil.render.textures import SCENE_KINDS

__all__ = ["Light", "Marking", "Photometric", "RenderedFrame", "Renderer", "SCENE_KINDS",
           "SceneSpec", "SimulatedCamera", "UgvTruth", "jitter_camera", "random_scene"]
