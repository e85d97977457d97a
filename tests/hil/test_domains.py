"""Domain randomisation: appearance families, free camera mounts, the domain filter, photos."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.dataset import sample_domain_inputs, write_dataset
from hil.poses import sample_frames
from hil.render.crawler import (
    APPEARANCE_FAMILIES,
    antenna_segment,
    crawler_parts,
    crawler_shape,
    family_of,
    livery,
    livery_index,
)
from hil.render.domains import (
    MOUNT_FAMILIES,
    DomainError,
    DomainFilter,
    parse_domain_list,
    place_in_view,
    random_lens,
    sample_domain,
)
from hil.render.photos import PHOTOS
from recovery.cli import main
from recovery.config import load_config
from recovery.geometry import Scene, invert_transform, transform_points
from recovery.keypoints.assembly import seen_from_above


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.from_config(load_config())


def test_livery_index_round_trips_the_family():
    for fam in APPEARANCE_FAMILIES:
        for k in (0, 7, 999):
            assert family_of(livery_index(fam, k)) == fam
    with pytest.raises(ValueError, match="appearance family"):
        livery_index("tiger", 0)
    with pytest.raises(ValueError, match="outside"):
        family_of(10**6)


def test_paper_family_is_dark_with_red_and_white_tape():
    lv = livery(livery_index("paper", 3))
    top = lv.textures["top"].astype(float)
    assert max(lv.body) < 100                      # black / dark grey body
    b, g, r = top[..., 0], top[..., 1], top[..., 2]
    red = (r > 150) & (g < 80) & (b < 80)
    white = (r > 190) & (g > 190) & (b > 190)
    assert red.mean() > 0.01 and white.mean() > 0.01   # tape and discs
    parts = crawler_parts(0.48, 0.72, 0.23, livery_index("paper", 3), False)
    names = {p.name for p in parts}
    assert "payload" in names and "mast" not in names


def test_some_random_family_ugvs_wear_a_photograph(monkeypatch):
    """A share of the random family's tops and sides are a shipped photo blended with the body
    colour instead of paint (the draw is part of the livery's own seed)."""
    import hil.render.crawler as crawler

    def top(k: int, share: float) -> np.ndarray:
        monkeypatch.setattr(crawler, "PHOTO_SKIN_SHARE", share)
        return crawler.livery.__wrapped__(livery_index("random", k)).textures["top"]

    ks = range(40)
    painted = {k: top(k, 0.0) for k in ks}
    as_shipped = {k: top(k, 0.4) for k in ks}
    skinned = [k for k in ks if not np.array_equal(as_shipped[k], painted[k])]
    assert 6 <= len(skinned) <= 28                   # about 40 %
    for k in skinned[:3]:                            # a photo, not a repaint
        diff = np.abs(as_shipped[k].astype(float) - painted[k].astype(float))
        assert diff.mean() > 10.0


def test_random_family_payloads_sit_on_either_half_and_the_others_on_the_front():
    """Renderer 19: a random-family payload is no cue to the front (the classic UGV's orange
    beacon is at its rear); every other family keeps its payloads on the front half (+Y), and
    the sensor head still marks the random family's front."""
    def centres_y(fam: str) -> list[float]:
        return [(d[2] + d[3]) / 2 for k in range(60)
                for d, _ in crawler_shape(livery_index(fam, k)).payloads]

    ys = np.array(centres_y("random"))
    assert 0.3 < (ys < 0).mean() < 0.7, (ys < 0).mean()
    assert all(crawler_shape(livery_index("random", k)).head for k in range(60))
    for fam in ("bright", "camo"):
        assert min(centres_y(fam)) > 0, fam
    # the halves come from their own generator: sizes, places across, heights and colours are
    # renderer 18's draws, only the sign of y differs
    import hil.render.crawler as crawler
    before = crawler._payloads(np.random.default_rng(5))
    after = crawler._payloads(np.random.default_rng(5), halves=np.random.default_rng(6))
    for (d0, c0), (d1, c1) in zip(before, after, strict=True):
        assert c0 == c1 and d0[:2] == d1[:2] and d0[4] == d1[4]
        assert (d0[2], d0[3]) in ((d1[2], d1[3]), (-d1[3], -d1[2]))


def test_families_differ_and_keep_an_antenna_optional():
    bodies = {fam: livery(livery_index(fam, 5)).body for fam in APPEARANCE_FAMILIES}
    assert len(set(bodies.values())) == len(APPEARANCE_FAMILIES)
    segs = [antenna_segment(0.48, 0.72, 0.23, livery_index("paper", k)) for k in range(40)]
    assert any(s is None for s in segs)
    assert antenna_segment(0.48, 0.72, 0.23, 0) is not None   # the classic nominal crawler


def test_domain_filter_checks_axes_and_values():
    f = DomainFilter(hold_out=parse_domain_list("appearance:bright,mount:low", "--hold-out"))
    assert "bright" not in f.allowed("appearance") and "low" not in f.allowed("mount")
    assert DomainFilter(only={"ground": ("mud",)}).allowed("ground") == ("mud",)
    with pytest.raises(DomainError, match="unknown domain axis"):
        DomainFilter(only={"weather": ("rain",)})
    with pytest.raises(DomainError, match="unknown ground"):
        DomainFilter(only={"ground": ("lava",)})
    with pytest.raises(DomainError, match="leaves no mount"):
        DomainFilter(only={"mount": ("low",)}, hold_out={"mount": ("low",)})
    with pytest.raises(DomainError, match="AXIS:VALUE"):
        parse_domain_list("bright", "--only")


def test_the_camo_family_is_blotched_and_held_out_by_the_protocol():
    import hil.render.crawler as crawler
    from hil.render.domains import PROTOCOL_HOLD_OUT

    assert "camo" in PROTOCOL_HOLD_OUT["appearance"] and "bright" in PROTOCOL_HOLD_OUT["appearance"]
    for k in range(5):
        lv = crawler.livery.__wrapped__(livery_index("camo", k))
        for face in ("top", "side"):
            px = lv.textures[face].reshape(-1, 3).astype(float)
            # two or three camouflage colours over the body: many pixels far from the body's
            far = np.abs(px - np.asarray(lv.body)).sum(axis=1) > 60
            assert 0.1 < far.mean() < 0.95, (k, face, far.mean())


def test_holding_camo_out_draws_what_the_four_older_families_drew(scene, monkeypatch):
    """Renderer 18 added camo; with it held out the domain draws are renderer 17's (so the
    training sets drawn before it stay what a new draw gives)."""
    import hil.render.domains as domains

    filt = DomainFilter(hold_out={"appearance": ("bright", "camo")})

    def draws() -> list[tuple]:
        rng = np.random.default_rng(7)
        out = []
        for _ in range(40):
            d = sample_domain(rng, scene, filt)
            out.append((d.appearance, d.ground, d.mount, None if d.T_world_cam is None
                        else tuple(np.round(d.T_world_cam.ravel(), 9))))
        return out

    with_camo = draws()
    older = {k: v for k, v in domains.WEIGHTS["appearance"].items() if k != "camo"}
    monkeypatch.setitem(domains.WEIGHTS, "appearance", older)
    filt = DomainFilter(hold_out={"appearance": ("bright",)})
    assert draws() == with_camo


def test_long_bands_run_the_whole_top():
    """The random family's bands (racing stripes, cross bands) span the whole length or width
    of the top, so they meet its outline."""
    from hil.render.crawler import _long_bands

    seen_along = seen_across = False
    for seed in range(30):
        img = np.full((360, 240, 3), 90.0, np.float32)
        _long_bands(np.random.default_rng(seed), img)
        changed = np.any(img != 90.0, axis=2)
        assert changed.any(), seed
        cols, rows = changed.all(axis=0), changed.all(axis=1)
        if cols.any():    # along the UGV: every changed pixel lies in a full-height column
            assert np.array_equal(changed, np.broadcast_to(cols, changed.shape)), seed
            seen_along = True
        else:             # across it: in full-width rows
            assert np.array_equal(changed, np.broadcast_to(rows[:, None], changed.shape)), seed
            seen_across = True
    assert seen_along and seen_across


def test_a_share_of_random_family_tops_carry_long_bands(monkeypatch):
    import hil.render.crawler as crawler

    def top(k: int, share: float) -> np.ndarray:
        monkeypatch.setattr(crawler, "RANDOM_BAND_SHARE", share)
        return crawler.livery.__wrapped__(livery_index("random", k)).textures["top"]

    ks = range(40)
    banded = [k for k in ks if not np.array_equal(top(k, 0.0), top(k, 0.35))]
    assert 5 <= len(banded) <= 25                    # about 35 %
    paper = crawler.livery.__wrapped__(livery_index("paper", 3)).textures["top"]
    monkeypatch.setattr(crawler, "RANDOM_BAND_SHARE", 1.0)
    assert np.array_equal(paper, crawler.livery.__wrapped__(livery_index("paper", 3))
                          .textures["top"])          # the other families keep their look


def test_random_lens_is_monotonic_barrel_within_the_fov_range():
    rng = np.random.default_rng(0)
    fam = MOUNT_FAMILIES["handheld"]
    for _ in range(50):
        cam = random_lens(rng, fam, 640, 360)
        hfov = 2 * np.degrees(np.arctan(320 / cam.K[0, 0]))
        assert 49.9 <= hfov <= 120.1
        k1 = cam.distortion[0]
        assert k1 <= 0
        # the image corner's radius is reached, and the distorted radius grows with the
        # undistorted one all the way there (so every pixel has one ray)
        r_d = np.hypot(max(cam.K[0, 2], 640 - cam.K[0, 2]) / cam.K[0, 0],
                       max(cam.K[1, 2], 360 - cam.K[1, 2]) / cam.K[1, 1])
        r = np.linspace(0, 2.0 * r_d, 2000)
        f = r * (1 + k1 * r**2)
        reach = np.nonzero(f >= r_d)[0]
        assert len(reach), "the image corner is beyond the lens model's reach"
        assert np.all(np.diff(f[:reach[0] + 1]) > 0)


def test_free_mount_places_the_ugv_in_view(scene):
    rng = np.random.default_rng(3)
    filt = DomainFilter(only={"mount": ("handheld",)})
    found = 0
    for _ in range(20):
        dom = sample_domain(rng, scene, filt)
        assert dom.camera is not None
        height = dom.T_world_cam[2, 3] + 0.165       # above the ground (z = -0.165 m)
        assert 0.5 - 1e-9 <= height <= 1.6 + 1e-9
        placed = place_in_view(rng, scene, dom.camera, dom.T_world_cam)
        if placed is None:
            continue
        found += 1
        T = scene.ugv_pose(*placed)
        pc = transform_points(invert_transform(dom.T_world_cam) @ T, scene.corners_ugv)
        px, front = dom.camera.project(pc)
        assert np.count_nonzero(front & dom.camera.in_image(px)) >= 3
    assert found >= 15


def test_front_share_turns_the_ugv_to_face_the_camera(scene):
    """With front_share 1 every placement shows the UGV from within 45 deg of its front (the
    camera's azimuth in F^R, as eval's identity check computes it); with 0, about a quarter."""
    rng = np.random.default_rng(5)
    filt = DomainFilter(only={"mount": ("handheld",)})

    def azimuths(share: float) -> list[float]:
        out = []
        for _ in range(40):
            dom = sample_domain(rng, scene, filt)
            placed = place_in_view(rng, scene, dom.camera, dom.T_world_cam, front_share=share)
            if placed is None:
                continue
            c = invert_transform(scene.ugv_pose(*placed)) @ np.append(dom.T_world_cam[:3, 3], 1)
            out.append(float(np.degrees(np.arctan2(c[0], c[1]))))
        return out

    front = azimuths(1.0)
    assert len(front) >= 30 and max(abs(a) for a in front) <= 45.0 + 1e-6
    uniform = azimuths(0.0)
    assert 0.1 <= np.mean([abs(a) <= 45.0 for a in uniform]) <= 0.45


def test_domain_inputs_are_deterministic_and_follow_the_filter(scene):
    samples = sample_frames(30, 4, scene)
    filt = DomainFilter(only={"appearance": ("paper",), "ground": ("asphalt",)})
    a = [sample_domain_inputs(scene, s, 9, filt) for s in samples]
    b = [sample_domain_inputs(scene, s, 9, filt) for s in samples]
    for x, y in zip(a, b, strict=True):
        assert x.domain.record() == y.domain.record()
        assert np.array_equal(x.T_cam_world, y.T_cam_world)
        assert x.spec == y.spec
        assert x.spec.kind == "asphalt"
        assert all(family_of(lv) == "paper" for lv in x.spec.liveries)


def test_domain_dataset_records_the_domain(tmp_path):
    paths = write_dataset(tmp_path / "d", 12, seed=2, splits={"test": 1.0}, workers=1,
                          progress=False,
                          domains=DomainFilter(only={"mount": ("high",),
                                                     "appearance": ("random",)}))
    data = json.loads(paths["test"].read_text())
    doms = [im["ugv_gt"]["domain"] for im in data["images"]]
    assert {d["mount"] for d in doms} == {"high"}
    assert {d["appearance"] for d in doms} == {"random"}
    # each frame records its own (random) lens
    fxs = {im["ugv_gt"]["camera"]["fx"] for im in data["images"]}
    assert len(fxs) > 6


def test_fresh_preview_draws_the_writers_domain_frames(tmp_path, scene):
    """``render --preview SHEET --domains --only ...`` (no --out) shows what the same render
    would write: the same frames of the requested domain, not the configured camera's."""
    from hil.dataset import render_with_options
    from hil.render.renderer import Renderer
    filt = DomainFilter(only={"appearance": ("paper",), "mount": ("handheld",)})
    paths = write_dataset(tmp_path / "d", 3, seed=4, splits={"test": 1.0}, workers=1,
                          progress=False, image_format="png", domains=filt)
    data = json.loads(paths["test"].read_text())
    base = Renderer(scene)
    for sample, im in zip(sample_frames(3, 4, scene), data["images"], strict=True):
        frame, renderer, domain = render_with_options(base, sample, 4, True, filt)
        assert domain == im["ugv_gt"]["domain"]
        assert domain["appearance"] == "paper" and domain["mount"] == "handheld"
        assert renderer.scene.camera is not scene.camera      # the mount's own lens
        written = cv2.imread(str(tmp_path / "d" / im["file_name"]), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(frame.image, written)
    sheet = tmp_path / "sheet.png"
    assert main(["render", "--preview", str(sheet), "--seed", "4", "--domains", "--only",
                 "appearance:paper,mount:handheld"]) == 0
    assert cv2.imread(str(sheet)).shape == (4 * 180, 4 * 320, 3)
    assert main(["render", "--preview", str(sheet), "--mix", "docked:0.5"]) == 2
    assert main(["render", "--preview", str(sheet), "--domains", "--only", "mount:moon"]) == 2


def test_photos_load_and_have_a_licence():
    from hil.render.photos import photo, seamless_tile
    for name, src in PHOTOS.items():
        assert src.licence in ("CC0", "public domain")
        img = photo(name)
        assert img.ndim == 3 and img.shape[2] == 3
    tile = seamless_tile(photo("grass"), 256)
    # mirrored tiling: the left and right columns (and top/bottom rows) match
    assert np.abs(tile[:, 0].astype(int) - tile[:, -1].astype(int)).mean() < 12
    assert np.abs(tile[0].astype(int) - tile[-1].astype(int)).mean() < 12


def test_domains_without_scikit_image_is_a_clear_error(tmp_path, monkeypatch):
    import hil.dataset
    from hil.dataset import DatasetError
    monkeypatch.setattr(hil.dataset, "photos_available", lambda: False)
    with pytest.raises(DatasetError, match="scikit-image"):
        write_dataset(tmp_path / "d", 4, domains=DomainFilter(), workers=1, progress=False)
    assert not (tmp_path / "d").exists()   # nothing written


def test_paper_ugv_has_a_bevelled_plate_on_tracks_with_the_real_layout():
    from hil.render.crawler import crawler_shape, paper_layout
    for k in (0, 3, 17):
        idx = livery_index("paper", k)
        parts = crawler_parts(0.48, 0.72, 0.23, idx, False)
        deck = next(p for p in parts if p.name == "deck")
        tags = {f.tag for f in deck.faces}
        assert {"deck.top", "deck.bevel_front", "deck.bevel_rear", "deck.bevel_left",
                "deck.bevel_right"} <= tags
        top = next(f for f in deck.faces if f.tag == "deck.top")
        # the top face is exactly the keypoint rectangle; the bevel lies outside and below it
        np.testing.assert_allclose(np.sort(np.abs(top.verts[:, :2]), axis=0)[-1], [0.24, 0.36])
        assert np.allclose(top.verts[:, 2], 0.115)
        others = np.concatenate([f.verts for f in deck.faces if f.tag != "deck.top"])
        assert others[:, 2].max() <= 0.115 + 1e-12
        names = [p.name for p in parts]
        assert not {"sensor", "mast", "hatch", "handle"} & set(names)
        assert names.count("payload") >= 4        # sensor, its top, the stop button, knobs
        red = [c for _, c in crawler_shape(idx).payloads if c[2] > 150 and c[0] < 80]
        assert len(red) == 1                      # one red stop button
        lay = paper_layout(idx)
        assert lay.disc_y - lay.disc_r > -0.36 and lay.disc_x + lay.disc_r < 0.24 + 0.03
        assert lay.button[1] < 0 < lay.panel[1]   # button at the rear, screen at the front
        # as on the real frames: discs a little ahead of the middle, the knobs beside the
        # button at the rear edge, a box on the rear (k3) and the front (k4) starboard corner
        assert 0 <= lay.disc_y <= 0.06
        assert all(abs(ky - lay.button[1]) < 0.02 for _, ky, _, _ in lay.knobs[:2])
        rb, fb = lay.rear_box, lay.front_box
        assert rb[0] > 0 and rb[2] < -0.3 and fb[0] > 0 and fb[3] > 0.3
        assert lay.tape_span[1][0] >= rb[3] and lay.tape_span[1][1] <= fb[2]
        assert antenna_segment(0.48, 0.72, 0.23, idx) is None
    # two paper liveries differ, one is deterministic
    a = livery(livery_index("paper", 1)).textures["top"]
    b = livery(livery_index("paper", 2)).textures["top"]
    assert a.shape == b.shape and not np.array_equal(a, b)
    livery.cache_clear()
    assert np.array_equal(a, livery(livery_index("paper", 1)).textures["top"])


def test_paper_frames_show_the_whole_ugv_from_above_without_occluders(scene):
    from hil.render.domains import PAPER_DISTANCE_M, PAPER_ELEVATION_DEG
    samples = sample_frames(40, 5, scene)
    filt = DomainFilter(only={"appearance": ("paper",)}, hold_out={"mount": ("low",)})
    placed = 0
    for s in samples:
        x = sample_domain_inputs(scene, s, 11, filt)
        assert x.spec.backdrop == ""
        assert not x.domain.occluders
        if x.domain.camera is None or s.kind == "edge":
            continue
        C = invert_transform(x.T_cam_world)[:3, 3]
        for T in x.poses:
            placed += 1
            horiz = np.hypot(*(T[:2, 3] - C[:2]))
            assert PAPER_DISTANCE_M[0] - 1e-9 <= horiz <= PAPER_DISTANCE_M[1] + 1e-9
            elev = np.degrees(np.arctan2(C[2] - T[2, 3], horiz))
            assert PAPER_ELEVATION_DEG[0] - 1e-6 <= elev <= PAPER_ELEVATION_DEG[1] + 1e-6
            px, front = x.camera.project(transform_points(x.T_cam_world @ T, scene.corners_ugv))
            assert front.all() and x.camera.in_image(px).all()
    assert placed >= 20


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_every_top_face_the_cameras_see_passes_the_assemblys_shape_check(scene, seed):
    """The assembly's opt-in check (``seen_from_above``) in undistorted coordinates: every
    camera pose and focal length the renderer draws (all mounts) sees each UGV's top face so,
    and its mirror reading (k1 <-> k4, k2 <-> k3) and a crossed one never. (Through the drawn
    barrel lenses a few views bend or cross the corner polygon: why the check is off by
    default.)"""
    import dataclasses

    rng = np.random.default_rng(seed)
    domain = sample_domain(rng, scene, DomainFilter())
    camera = dataclasses.replace(domain.camera or scene.camera, distortion=np.zeros(5))
    T_world_cam = (invert_transform(scene.T_cam_world) if domain.T_world_cam is None
                   else domain.T_world_cam)
    pose = place_in_view(rng, scene, camera, T_world_cam, need=4)
    if pose is None:
        return
    T_cam_ugv = invert_transform(T_world_cam) @ scene.ugv_pose(*pose)
    px, front = camera.project(transform_points(T_cam_ugv, scene.corners_ugv))
    assert front.all()
    assert seen_from_above(px), (domain.mount, px)
    assert seen_from_above(px[[0, 1, 3]])               # 3 corners: k3 missing
    assert not seen_from_above(px[[3, 2, 1, 0]])        # the mirror reading
    assert not seen_from_above(px[[0, 2, 1, 3]])        # a crossed one
