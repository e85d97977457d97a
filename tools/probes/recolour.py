"""Probe: a COCO set whose frames are recoloured as a whole (the labels unchanged), to measure
how much a network leans on colour: ``--hue DEG`` turns every pixel's hue by DEG degrees
(ground, sky and UGV alike; greys stay grey), ``--saturation F`` scales the saturation by F,
``--gray`` keeps the luminance only. Score the new set with ``ugv-recovery eval`` or
``tools/probes/misses.py`` beside the original (the hue turn and saturation are the training's
own, ``recovery.kpnet.augment.turn_hue``). Not part of the library::

    python tools/probes/recolour.py SRC_JSON OUT_DIR (--hue DEG | --saturation F | --gray)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from recovery.kpnet.augment import turn_hue


def recolour(img: np.ndarray, hue_deg: float = 0.0, saturation: float = 1.0,
             gray: bool = False) -> np.ndarray:
    """``img`` (BGR uint8) with its hue turned by ``hue_deg`` degrees and its saturation scaled
    by ``saturation``, or its luminance only (``gray``, three equal channels)."""
    if gray:
        return cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    return turn_hue(img, int(round(hue_deg / 2.0)), saturation)   # 2 deg per OpenCV hue unit


def recolour_set(src: Path, out: Path, hue_deg: float = 0.0, saturation: float = 1.0,
                 gray: bool = False) -> int:
    """Write the recoloured frames of COCO file ``src`` and ``out/test.json`` (the same labels,
    the frames lossless PNG); the number of frames."""
    doc = json.loads(src.read_text())
    (out / "images").mkdir(parents=True, exist_ok=True)
    for im in doc["images"]:
        img = cv2.imread(str(src.parent / im["file_name"]), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(src.parent / im["file_name"])
        name = "images/" + Path(im["file_name"]).stem + ".png"
        cv2.imwrite(str(out / name), recolour(img, hue_deg, saturation, gray))
        im["file_name"] = name
    (out / "test.json").write_text(json.dumps(doc))
    return len(doc["images"])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=Path)
    p.add_argument("out", type=Path)
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--hue", type=float, metavar="DEG")
    how.add_argument("--saturation", type=float, metavar="F")
    how.add_argument("--gray", action="store_true")
    a = p.parse_args(argv)
    if a.saturation is not None and a.saturation < 0:
        p.error(f"--saturation must be >= 0, got {a.saturation}")
    n = recolour_set(a.src, a.out, a.hue or 0.0,
                     1.0 if a.saturation is None else a.saturation, a.gray)
    print(f"{n} frames -> {a.out / 'test.json'}")


if __name__ == "__main__":
    main()
