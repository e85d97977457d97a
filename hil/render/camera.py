"""A simulated carrier camera for HIL runs and the demo: one fixed scene, the UGV wherever the
simulation puts it, fresh sensor noise per frame.

    cam = SimulatedCamera(Scene.from_config(load_config()), seed=3, kind="asphalt")
    frame = cam.capture(T_world_ugv, velocity=(vx, vy, 0.0))   # RenderedFrame
    frame.image, frame.ugvs[0].corners_px, frame.ugvs[0].visibility
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from hil.render.renderer import RenderedFrame, Renderer
from hil.render.sampling import random_scene
from hil.render.spec import SceneSpec
from recovery.geometry import Scene, invert_transform


class SimulatedCamera:
    """Renders the configured camera's view of the UGV(s) in one scene.

    The scene (ground, light, distractors, livery, camera response) is drawn once from ``seed``
    (or given as ``spec``); each :meth:`capture` changes only the sensor-noise seed, so frames of
    a run look like one camera filming one place. ``distractors=False`` keeps the view clear of
    objects (they could stand in the UGV's path in a closed-loop run). Deterministic: the n-th
    capture of a camera built with the same arguments returns the same bytes.
    """

    def __init__(self, scene: Scene, seed: int = 0, kind: str | None = None,
                 spec: SceneSpec | None = None, distractors: bool = False) -> None:
        self.renderer = Renderer(scene)
        if spec is None:
            rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xCA3])
            T_world_cam = invert_transform(scene.T_cam_world)
            spec = random_scene(rng, (), camera_xy=(float(T_world_cam[0, 3]),
                                                    float(T_world_cam[1, 3])), kind=kind,
                                seed=int(seed))
            # Milder camera response than the training mix: no recompression or defocus.
            spec = dataclasses.replace(spec, photometric=dataclasses.replace(
                spec.photometric, jpeg_quality=0, blur_sigma=0.0, shake_px=0.0))
            if not distractors:
                spec = dataclasses.replace(spec, distractors=())
        self.spec = spec
        self.frames = 0

    def capture(self, T_world_ugv: ArrayLike | Sequence[ArrayLike] | None,
                velocity: ArrayLike | Sequence[ArrayLike] | None = None) -> RenderedFrame:
        """Render the next frame with the UGV at ``T_world_ugv`` (4x4, a list of them, or None
        for an empty view); ``velocity`` (m/s, world, per UGV) adds motion blur."""
        if T_world_ugv is None:
            poses: list[np.ndarray] = []
        else:
            arr = np.asarray(T_world_ugv, dtype=float)
            poses = [arr] if arr.ndim == 2 else list(arr)
        vel = None
        if velocity is not None:
            v = np.asarray(velocity, dtype=float)
            vel = [v] if v.ndim == 1 else list(v)
        spec = dataclasses.replace(self.spec, seed=(self.spec.seed * 1_000_003 + self.frames)
                                   & 0x7FFFFFFF)
        self.frames += 1
        return self.renderer.render(poses, spec, velocities=vel)
