"""The plate swap: the donor's plate lands exactly on the target's quad; the CLI reports both
ways with the authors' shipped model on the hand-labelled real frames."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from recovery.offline.keypoint_eval.plate_swap import (
    PlateImage,
    PlateSwapError,
    paste_plate,
    plate_swap,
)

REAL = Path(__file__).resolve().parents[3] / "data" / "real_ugv" / "labels.json"


def _image(quad: np.ndarray, inside: tuple[int, int, int], outside: int) -> PlateImage:
    img = np.full((120, 200, 3), outside, np.uint8)
    cv2.fillConvexPoly(img, np.round(quad).astype(np.int32), inside)
    return PlateImage(img, quad.astype(float))


def test_the_donor_plate_covers_the_target_quad_and_nothing_else():
    target = _image(np.array([[150, 90], [140, 30], [60, 35], [50, 95]]), (10, 20, 30), 200)
    donor = _image(np.array([[80, 100], [90, 20], [20, 15], [15, 110]]), (0, 0, 250), 90)
    out = paste_plate(target, donor)
    inner = np.zeros(out.shape[:2], np.uint8)
    cv2.fillConvexPoly(inner, np.array([[145, 85], [136, 36], [65, 40], [56, 90]]), 1)
    assert np.all(out[inner > 0] == (0, 0, 250))        # the donor's plate, inside
    far = np.ones(out.shape[:2], bool)
    far[20:110, 40:160] = False
    assert np.all(out[far] == 200)                      # the target's context, outside


def test_a_plate_pasted_on_its_own_image_changes_nothing():
    t = _image(np.array([[150, 90], [140, 30], [60, 35], [50, 95]]), (10, 120, 30), 200)
    np.testing.assert_array_equal(paste_plate(t, t), t.image)


def test_an_empty_set_is_refused():
    t = _image(np.array([[150, 90], [140, 30], [60, 35], [50, 95]]), (10, 120, 30), 200)
    with pytest.raises(PlateSwapError, match="donor set"):
        plate_swap(None, [t], [])
    with pytest.raises(PlateSwapError, match="evaluated set"):
        plate_swap(None, [], [t])


def test_eval_plate_swap_of_the_real_frames_with_their_own_plates(capsys):
    """Real frames with each other's plates: 4 x 4 pairs; a plate pasted on its own frame is
    the frame itself, so the 4 diagonal pairs score as the frames do."""
    from recovery.cli import main

    assert main(["eval", "--data", str(REAL), "--model", "star-authors", "--threads", "1",
                 "--plate-swap", str(REAL), "--json"]) == 0
    out = capsys.readouterr().out
    assert "plate swap: the top plates of 4 images" in out
    swap = json.loads(out.strip().splitlines()[-1])["plate_swap"]
    assert swap["as_is"]["pairs"] == 4 and swap["swapped"]["pairs"] == 16
    assert swap["as_is"]["corners"] == 16 and swap["swapped"]["corners"] == 64
    assert swap["as_is"]["peaks"] >= 12      # the authors' model's peaks on the real UGVs
    assert swap["swapped"]["peaks"] >= swap["as_is"]["peaks"]


def test_eval_plate_swap_limit_must_be_positive(capsys):
    from recovery.cli import main

    assert main(["eval", "--data", str(REAL), "--model", "star-authors", "--threads", "1",
                 "--plate-swap", str(REAL), "--plate-swap-limit", "0"]) == 2
    assert "--plate-swap-limit must be >= 1" in capsys.readouterr().err
