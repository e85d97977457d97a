"""Real photographs for domain randomisation: ground textures and backdrops.

The photos are the sample images that ship inside the scikit-image wheel (``skimage/data``), so
nothing is downloaded. Each is public domain or CC0 (the source and licence of every one is in
:data:`PHOTOS`, taken from scikit-image's own docstrings). scikit-image is an optional dependency
(the ``train`` extra): without it, :func:`photo` raises a clear error and the renderer's
procedural textures remain.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np


@dataclass(frozen=True)
class PhotoSource:
    """One shipped photograph: its file in ``skimage/data``, what it shows, source and licence."""

    file: str
    use: str            # "ground" (a texture seen from above) or "backdrop" (a scene behind)
    source: str
    licence: str


#: The photographs used, with their provenance (from scikit-image's docstrings).
PHOTOS: dict[str, PhotoSource] = {
    "grass": PhotoSource("grass.png", "ground", "DeviantArt linolafett, Grass-01", "CC0"),
    "gravel": PhotoSource("gravel.png", "ground", "CC0Textures Gravel04", "CC0"),
    "brick": PhotoSource("brick.png", "ground", "CC0Textures Bricks25", "CC0"),
    "astronaut": PhotoSource("astronaut.png", "backdrop", "NASA Great Images (Eileen Collins)",
                             "public domain"),
    "chelsea": PhotoSource("chelsea.png", "backdrop", "Stefan van der Walt", "CC0"),
    "coffee": PhotoSource("coffee.png", "backdrop", "Rachel Michetti, Pikolo Espresso Bar", "CC0"),
    "camera": PhotoSource("camera.png", "backdrop", "Lav Varshney", "CC0"),
    "rocket": PhotoSource("rocket.jpg", "backdrop", "SpaceX Photos (DSCOVR launch)",
                          "public domain"),
}
GROUND_PHOTOS = tuple(k for k, v in PHOTOS.items() if v.use == "ground")
BACKDROP_PHOTOS = tuple(k for k, v in PHOTOS.items() if v.use == "backdrop")


class PhotoUnavailable(RuntimeError):
    """scikit-image (which ships the photographs) is not installed."""


def _data_dir() -> Path:
    try:
        import skimage
    except ImportError:
        raise PhotoUnavailable("the photographic textures need scikit-image "
                               "(pip install -e '.[train]')") from None
    return Path(skimage.__file__).parent / "data"


def photos_available() -> bool:
    """Whether the photographs can be loaded (scikit-image installed)."""
    try:
        _data_dir()
    except PhotoUnavailable:
        return False
    return True


@lru_cache(maxsize=16)
def photo(name: str) -> np.ndarray:
    """The photograph ``name`` (a key of :data:`PHOTOS`) as BGR uint8 (grey ones as 3 channels)."""
    if name not in PHOTOS:
        raise ValueError(f"unknown photo {name!r}; expected one of {sorted(PHOTOS)}")
    path = _data_dir() / PHOTOS[name].file
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise PhotoUnavailable(f"cannot read {path}")
    return img


def seamless_tile(img: np.ndarray, size: int) -> np.ndarray:
    """A seamless ``size`` x ``size`` tile of ``img``: the image and its mirror images 2 x 2
    (so every edge meets its own mirror), resized."""
    top = np.concatenate([img, img[:, ::-1]], axis=1)
    big = np.concatenate([top, top[::-1]], axis=0)
    return cv2.resize(big, (size, size), interpolation=cv2.INTER_AREA)
