"""Several COCO keypoint files as one: for a validation or tuning set that mixes renderers or
labelling sessions (``ugv-recovery data merge``).

Each file is read by the strict reader (:func:`recovery.coco.load_coco_keypoints`: keypoints
mapped to k1..k4 by name, images resolved), so a broken input is a :class:`~recovery.coco.CocoError`
naming it, and the result is written in our canonical form: one ``ugv`` category, keypoints in
k1..k4 order, absolute image paths, image and annotation ids renumbered from 1, and each image's
``ugv_gt`` record (true corners, domains) kept with its annotation ids renumbered to match.
``interleave`` takes the files' images in turn (1st of each file, 2nd of each, ...; a shorter
file simply ends), so that ``eval --limit N`` or ``train --val-limit N`` draws on every file;
otherwise they are concatenated in order.
"""

from __future__ import annotations

import copy
from pathlib import Path

from recovery.coco import CocoImage, annotation_dict, coco_document, load_coco_keypoints


def _in_turn(groups: list[tuple[CocoImage, ...]]) -> list[CocoImage]:
    longest = max((len(g) for g in groups), default=0)
    return [g[i] for i in range(longest) for g in groups if i < len(g)]


def merge_coco(paths: list[str | Path], interleave: bool = True) -> dict:
    """One canonical COCO keypoint document of the files ``paths`` (see the module docstring).

    Raises:
        CocoError: a file that the strict reader refuses.
        ValueError: no file given.
    """
    if not paths:
        raise ValueError("merge_coco: no input file")
    sets = [load_coco_keypoints(p) for p in paths]
    images = (_in_turn([s.images for s in sets]) if interleave
              else [im for s in sets for im in s.images])
    out_images, out_anns = [], []
    for image_id, im in enumerate(images, start=1):
        new_ids = {}
        for u in im.ugvs:
            new_ids[u.annotation_id] = len(out_anns) + 1
            out_anns.append(annotation_dict(u, image_id, new_ids[u.annotation_id]))
        entry = {"id": image_id, "file_name": str(Path(im.path).resolve()), "width": im.width,
                 "height": im.height}
        if im.extra is not None:
            extra = copy.deepcopy(im.extra)
            for rec in extra.get("ugvs", []) or []:
                if isinstance(rec, dict) and rec.get("annotation_id") in new_ids:
                    rec["annotation_id"] = new_ids[rec["annotation_id"]]
            entry["ugv_gt"] = extra
        out_images.append(entry)
    sources = [str(Path(p)) for p in paths]
    info = {"description": f"{'interleaved' if interleave else 'concatenated'} merge of "
                           + ", ".join(sources),
            "sources": sources, "order": "interleaved" if interleave else "concatenated"}
    return coco_document(out_images, out_anns, info)
