"""Renderer: geometry of the drawn UGV vs the camera model, visibility flags, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hil.render import Light, Photometric, Renderer, SceneSpec
from hil.render.canvas import IdealCanvas
from hil.render.objects import Distractor
from hil.render.textures import SCENE_KINDS, TILE, ground_texture
from recovery.config import load_config
from recovery.geometry import Scene, transform_points


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.from_config(load_config())


@pytest.fixture(scope="module")
def renderer(scene: Scene) -> Renderer:
    return Renderer(scene)


#: Light from straight above with no diffuse term: no visible shadows, plain photometrics.
PLAIN = SceneSpec(kind="concrete", show_frame=False,
                  light=Light(elevation=math.pi / 2, ambient=1.0, diffuse=0.0))


def _blob_centroid(canvas: IdealCanvas, u: float, v: float) -> tuple[float, float]:
    """Draw a small Gaussian at ideal pixel (u, v), distort it, return the output centroid."""
    img = np.zeros((canvas.size[1], canvas.size[0]), np.float32)
    ys, xs = np.mgrid[int(v) - 6:int(v) + 7, int(u) - 6:int(u) + 7]
    img[ys, xs] = np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * 1.5 ** 2))
    out = canvas.distort(img)
    yy, xx = np.mgrid[0:out.shape[0], 0:out.shape[1]]
    m = out.sum()
    return float((out * xx).sum() / m), float((out * yy).sum() / m)


def test_distortion_remap_matches_camera_model(scene: Scene, renderer: Renderer) -> None:
    """A point drawn at its ideal canvas projection lands at CameraModel.project (< 0.5 px)."""
    rng = np.random.default_rng(1)
    cam = scene.camera
    errs = []
    for _ in range(12):
        T = scene.ugv_pose(rng.uniform(-3, 3), rng.uniform(0, 8), rng.uniform(-3, 3))
        pc = transform_points(scene.T_cam_world @ T, scene.corners_ugv)
        px, _ = cam.project(pc)
        ideal = renderer.canvas.project(pc)
        for c in range(4):
            if cam.in_image(px[c:c + 1], margin=8)[0]:
                cx, cy = _blob_centroid(renderer.canvas, *ideal[c])
                errs.append(math.hypot(cx - px[c, 0], cy - px[c, 1]))
    # The image corners are where the distortion is strongest.
    for x, y in ((10.0, 10.0), (629.0, 349.0), (10.0, 349.0), (629.0, 10.0)):
        ray = cam.unproject([[x, y]])
        u, v = renderer.canvas.project(ray)[0]
        cx, cy = _blob_centroid(renderer.canvas, u, v)
        errs.append(math.hypot(cx - x, cy - y))
    assert len(errs) > 20
    assert max(errs) < 0.5


def test_drawn_top_face_is_the_ground_truth_quad(scene: Scene, renderer: Renderer) -> None:
    """The deck's top face is drawn at the ideal projection of k1..k4, and the reported corners
    are the camera model's projection of the UGV's corners."""
    for x, y, yaw in ((0.0, 1.0, 0.3), (-1.5, 4.0, 2.5), (2.0, 6.5, -1.2)):
        T = scene.ugv_pose(x, y, yaw)
        fr = renderer.render([T], PLAIN)
        truth = fr.ugvs[0]
        expect, _ = scene.project_corners(T)
        np.testing.assert_allclose(truth.corners_px, expect, atol=1e-9)
        top = [p for name, tag, p in fr.faces if name == "ugv0" and tag == "deck.top"]
        assert len(top) == 1
        pc = transform_points(scene.T_cam_world @ T, scene.corners_ugv)
        ideal = renderer.canvas.project(pc)
        # Top face vertices are (x0,y0),(x1,y0),(x1,y1),(x0,y1) = k2, k3, k4, k1.
        np.testing.assert_allclose(top[0], ideal[[1, 2, 3, 0]], atol=1e-9)


def test_ugv_is_drawn_where_the_corners_are(scene: Scene, renderer: Renderer) -> None:
    T = scene.ugv_pose(0.4, 2.0, 1.0)
    with_ugv = renderer.render([T], PLAIN).image.astype(int)
    without = renderer.render([], PLAIN).image.astype(int)
    diff = np.abs(with_ugv - without).sum(axis=2) > 30
    px, _ = scene.project_corners(T)
    centre = px.mean(axis=0).round().astype(int)
    assert diff[centre[1] - 2:centre[1] + 3, centre[0] - 2:centre[0] + 3].all()
    # Nothing changes far from the UGV (no shadow: light from straight above, no diffuse).
    assert not diff[:40, :40].any()


def test_visibility_outside_the_image(scene: Scene, renderer: Renderer) -> None:
    # Far to the left at 2 m: the port corners leave the image.
    T = None
    for x in np.linspace(-1.0, -3.0, 81):
        T = scene.ugv_pose(float(x), 1.5, math.pi / 2)   # facing -X, sliding out to the left
        px, front = scene.project_corners(T)
        inside = scene.camera.in_image(px)
        if 0 < inside.sum() < 4:
            break
    fr = renderer.render([T], PLAIN)
    vis = fr.ugvs[0].visibility
    np.testing.assert_array_equal(vis == 0, ~inside)
    assert set(vis[inside].tolist()) == {2}
    # True corners are still reported outside the image.
    assert np.all(np.isfinite(fr.ugvs[0].corners_px))


def test_visibility_under_an_occluder(scene: Scene, renderer: Renderer) -> None:
    """A low box between the camera and one corner makes that corner v=1, the others stay 2."""
    T = scene.ugv_pose(0.0, 3.0, 0.0)
    corners_w = transform_points(T, scene.corners_ugv)
    cam = -scene.T_cam_world[:3, :3].T @ scene.T_cam_world[:3, 3]
    k = 1   # k2: rear-left, nearest the camera when the UGV faces away
    ray = corners_w[k] - cam
    t = (1.0 - cam[1]) / ray[1]          # where the line of sight crosses y = 1 m
    p = cam + t * ray
    gz = -(scene.ugv.height / 2 + scene.frame.height)
    box = Distractor("box", float(p[0]), float(p[1]), 0.0, (0.12, 0.12, float(p[2] - gz) + 0.04),
                     (200, 50, 50))
    fr = renderer.render([T], SceneSpec(kind="asphalt", show_frame=False, distractors=(box,)))
    vis = fr.ugvs[0].visibility
    assert vis[k] == 1
    assert [int(v) for i, v in enumerate(vis) if i != k] == [2, 2, 2]
    # A pole behind the UGV does not occlude it.
    far = Distractor("pole", float(corners_w[k][0]), 5.0, 0.0, (0.12, 0.12, 2.0), (200, 50, 50))
    fr = renderer.render([T], SceneSpec(kind="asphalt", show_frame=False, distractors=(far,)))
    assert fr.ugvs[0].visibility.tolist() == [2, 2, 2, 2]


def test_two_ugvs_each_get_their_truth(scene: Scene, renderer: Renderer) -> None:
    """Two UGVs in a row: both reported in pose order; the near one (same height, seen from
    above) does not hide the far one's top corners, a tall person in front does."""
    back = scene.ugv_pose(0.0, 3.0, 0.0)
    front = scene.ugv_pose(0.0, 2.2, 0.0)
    fr = renderer.render([back, front], PLAIN)
    assert len(fr.ugvs) == 2
    np.testing.assert_allclose(fr.ugvs[0].T_world_ugv, back)
    np.testing.assert_allclose(fr.ugvs[1].T_world_ugv, front)
    assert fr.ugvs[0].visibility.tolist() == [2, 2, 2, 2]
    assert fr.ugvs[1].visibility.tolist() == [2, 2, 2, 2]
    person = Distractor("person", 0.0, 1.6, 0.0, (0.6, 0.6, 1.8), (90, 90, 160), (40, 40, 40))
    fr = renderer.render([back], SceneSpec(**{**PLAIN.__dict__, "distractors": (person,)}))
    assert (fr.ugvs[0].visibility == 1).sum() >= 2


def test_same_inputs_same_bytes(scene: Scene, renderer: Renderer) -> None:
    spec = SceneSpec(kind="grass", photometric=Photometric(noise_sigma=4.0, vignette=0.3,
                                                           jpeg_quality=60, exposure_s=0.02),
                     seed=7, distractors=(Distractor("cone", 1.0, 3.0, 0.0, (0.3, 0.3, 0.5),
                                                     (0, 100, 240)),))
    T = scene.ugv_pose(0.5, 2.5, 0.7)
    a = renderer.render([T], spec, velocities=[np.array([0.0, -0.5, 0.0])]).image
    b = Renderer(scene).render([T], spec, velocities=[np.array([0.0, -0.5, 0.0])]).image
    assert a.shape == (360, 640, 3) and a.dtype == np.uint8
    assert a.tobytes() == b.tobytes()
    c = renderer.render([T], SceneSpec(**{**spec.__dict__, "seed": 8})).image
    assert c.tobytes() != a.tobytes()     # the noise follows the seed


def test_front_and_rear_look_different(scene: Scene, renderer: Renderer) -> None:
    """A half turn changes the picture (a plain box would look the same)."""
    a = renderer.render([scene.ugv_pose(0.0, 1.5, 0.0)], PLAIN).image.astype(int)
    b = renderer.render([scene.ugv_pose(0.0, 1.5, math.pi)], PLAIN).image.astype(int)
    px, _ = scene.project_corners(scene.ugv_pose(0.0, 1.5, 0.0))
    x0, y0 = px.min(axis=0).astype(int)
    x1, y1 = px.max(axis=0).astype(int)
    assert np.abs(a[y0:y1, x0:x1] - b[y0:y1, x0:x1]).mean() > 10


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_ground_textures_are_seamless_and_cached(kind: str) -> None:
    tex = ground_texture(kind, 1)
    assert tex.detail.shape == (TILE, TILE, 3) and tex.detail.dtype == np.uint8
    assert ground_texture(kind, 1) is tex
    d = tex.detail.astype(float)
    # The wrap-around seam is no stronger than an ordinary neighbouring-column step.
    seam = np.abs(d[:, 0] - d[:, -1]).mean()
    inner = np.abs(np.diff(d, axis=1)).mean()
    assert seam < 3 * inner + 4
    assert d.std() > 3   # not a flat colour


def test_bad_inputs_raise(renderer: Renderer) -> None:
    with pytest.raises(ValueError, match="pose 0"):
        renderer.render([np.eye(3)], PLAIN)
    with pytest.raises(ValueError, match="velocities"):
        renderer.render([np.eye(4)], PLAIN, velocities=[])
    with pytest.raises(ValueError, match="scene kind"):
        ground_texture("lava")
    with pytest.raises(ValueError, match="distractor kind"):
        Distractor("tree", 0, 0, 0, (1, 1, 1), (0, 0, 0))


def test_simulated_camera(scene: Scene) -> None:
    from hil.render import SimulatedCamera
    cam = SimulatedCamera(scene, seed=2, kind="grass")
    T = scene.ugv_pose(0.0, 2.0, 0.0)
    a = cam.capture(T, velocity=(0.0, -0.5, 0.0))
    b = cam.capture(T)
    assert a.spec.kind == "grass" and not a.spec.distractors
    assert len(a.ugvs) == 1 and a.ugvs[0].visibility.tolist() == [2, 2, 2, 2]
    assert a.image.tobytes() != b.image.tobytes()          # fresh noise per frame
    again = SimulatedCamera(scene, seed=2, kind="grass").capture(T, velocity=(0.0, -0.5, 0.0))
    assert again.image.tobytes() == a.image.tobytes()
    assert cam.capture(None).ugvs == ()


def test_glossy_floor_mirrors_the_ugv_below_it(scene: Scene, renderer: Renderer) -> None:
    """A glossy floor draws the UGV's mirror image below it (image rows under the hull change,
    the ground far away does not) and leaves the UGV's own pixels and ground truth alone."""
    T = scene.ugv_pose(0.2, 2.0, 0.4)
    # A bright floor so the dark hull's reflection shows.
    matt = dataclasses.replace(PLAIN, kind="sports_hall")
    glossy = dataclasses.replace(matt, floor_gloss=0.6, gloss_blur_px=1.0)
    a, b = renderer.render([T], matt), renderer.render([T], glossy)
    diff = np.abs(a.image.astype(int) - b.image.astype(int)).sum(axis=2) > 30
    np.testing.assert_array_equal(a.ugvs[0].corners_px, b.ugvs[0].corners_px)
    np.testing.assert_array_equal(a.ugvs[0].visibility, b.ugvs[0].visibility)
    hull = np.concatenate([p for name, _, p in b.faces if name == "ugv0"])
    bottom = int(hull[:, 1].max())
    cx = int(hull[:, 0].mean())
    assert diff[bottom + 2:bottom + 25, cx - 10:cx + 10].mean() > 0.5   # the mirror image
    assert not diff[:40, :40].any()                                       # far ground unchanged
    px, _ = scene.project_corners(T)
    c = px.mean(axis=0).round().astype(int)
    assert not diff[c[1] - 2:c[1] + 3, c[0] - 2:c[0] + 3].any()          # the UGV covers it


def test_random_scenes_give_some_indoor_floors_gloss() -> None:
    """Glossy floors come with the indoor kinds only, in about GLOSSY_INDOOR_SHARE of them."""
    from hil.render.sampling import GLOSS_STRENGTH, GLOSSY_INDOOR_SHARE, INDOOR, random_scene

    rng = np.random.default_rng(3)
    specs = [random_scene(rng, [(0.0, 3.0)]) for _ in range(300)]
    indoor = [s for s in specs if s.kind in INDOOR]
    assert all(s.floor_gloss == 0.0 for s in specs if s.kind not in INDOOR)
    share = np.mean([s.floor_gloss > 0 for s in indoor])
    assert abs(share - GLOSSY_INDOOR_SHARE) < 0.15
    assert all(GLOSS_STRENGTH[0] <= s.floor_gloss <= GLOSS_STRENGTH[1]
               for s in indoor if s.floor_gloss > 0)
