"""The paper authors' released UGV-KPNet* (MIT (c) 2020 Jie Li), rebuilt from its state dict,
behind our ONNX model contract.

The checkpoint (``robotkp_UGVPoseNet_v0.6_best.pth``, github: waterljwant/UGV-KPNet) is a
``nn.DataParallel`` state dict, 326,861 parameters. The network here is written from the key
names and shapes (and the facts in ``shared/authors_model/README.md``), not from their code:

- input 360 x 640 **BGR**, ``x / 256 - 0.5`` (x the uint8 value);
- stem ``network.conv1``: 3x3/2 conv 3 -> 24 (no bias) + BN + ReLU, then 3x3/2 max-pool (pad 1);
- ``network.stage_2_1 .. stage_5_1``: 4 ShuffleNetV2 units each, widths 64, 128, 192, 256, all
  at stride 8 (only the first unit of stage 2 is strided). First unit of a stage: ``banch1``
  (dw 3x3 + BN, 1x1 + BN + ReLU) and ``banch2`` (1x1 + BN, dw 3x3 + BN, 1x1 + BN + ReLU) on the
  whole input, concatenated; other units: split in half, ``banch2`` on the second half,
  concatenated after the first half. Channel shuffle (2 groups) after every unit. ``banch2`` has
  no ReLU after its first 1x1 conv (the "improved shuffle block").
- heads ``paf`` 1x1 256 -> 8 and ``heatmap`` 1x1 256 -> 5 (with bias), stride 8.

:class:`AuthorsContract` wraps it for our runtime: our normalised RGB blob
(``recovery.keypoints.preprocess.letterbox``) is turned back into their BGR ``x / 256 - 0.5``
inside the graph, and their output channels are permuted (and PAF vectors negated where their
edge runs the other way) into the contract's order: heatmaps k1..k4, background; PAFs
(x, y) of k1->k2, k2->k3, k3->k4, k4->k1. The permutation constants below were read off the
network's outputs on the 4 real frames in ``shared/real_ugv`` (see :data:`ORDER_NOTE`).

Regenerate the shipped ONNX::

    python -m recovery.kpnet.authors --checkpoint robotkp_UGVPoseNet_v0.6_best.pth \\
        --out recovery/data/models/ugv_kpnet_star_authors.onnx
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import torch
from torch import nn

from recovery.kpnet import MEAN_RGB, STD_RGB

log = logging.getLogger(__name__)

VARIANT = "star-authors"
SOURCE = ("github: waterljwant/UGV-KPNet, robotkp_UGVPoseNet_v0.6_best.pth (UGV-KPNet*, trained "
          "by the paper's authors on their real UGVKP images); rebuilt from its state dict by "
          "recovery.kpnet.authors")
LICENCE = "MIT (c) 2020 Jie Li"
STAGE_WIDTHS = (64, 128, 192, 256)
UNITS_PER_STAGE = 4
STEM_WIDTH = 24

#: Our heatmap channel c (k1..k4, background) is their channel HEATMAP_FROM[c].
HEATMAP_FROM = (0, 1, 2, 3, 4)
#: Our PAF edge e (k1->k2, k2->k3, k3->k4, k4->k1) is their PAF pair PAF_FROM[e] (their channels
#: 2p, 2p + 1 = x, y), multiplied by PAF_SIGN[e] (-1: their edge runs the other way).
PAF_FROM = (0, 1, 2, 3)
PAF_SIGN = (1.0, 1.0, 1.0, 1.0)
#: How the permutation was found (kept beside the constants).
ORDER_NOTE = """
Found on the 4 real frames of shared/real_ugv (argmax of each corner channel, PAF line integrals
between the peaks): their heatmap channels 0..3 are corners in cyclic order and channel 4 is the
background (mean ~1.0); their PAF pair p (channels 2p, 2p+1 = x, y in image axes) points from
their corner p to corner p+1 (mod 4): mean dot product with the unit vector 0.86..0.98 on its own
edge, |dot| < 0.25 on the others, 3 clear frames of 4 (in real-012 the peaks of opposite corners
merge). Their order winds the same way round the top face as ours (not mirrored) and their edges
0->1 and 2->3 are the long, taped, track-side edges, as our k1->k2 (port) and k3->k4
(starboard). So the mapping is the identity. Left open: a half turn (their 0,1,2,3 = our
k3,k4,k1,k2) fits the same geometry; the identity puts the front (our k4->k1 edge) at the end
with the black box/panel, which faces the camera in all 4 frames (a UGV driving towards the
carrier), the red button at the rear. A still cannot prove which end is the front.
"""


def channel_shuffle(x: torch.Tensor, groups: int = 2) -> torch.Tensor:
    n, c, h, w = x.shape
    return x.reshape(n, groups, c // groups, h, w).transpose(1, 2).reshape(n, c, h, w)


def _bn(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c)


def _dw(c: int, stride: int) -> nn.Conv2d:
    return nn.Conv2d(c, c, 3, stride, 1, groups=c, bias=False)


def _pw(cin: int, cout: int) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 1, 1, 0, bias=False)


class AuthorsShuffleUnit(nn.Module):
    """One ShuffleNetV2 unit with the checkpoint's layout (``banch1`` only in a stage's first).

    ``banch2`` = 1x1 + BN, dw 3x3 + BN, 1x1 + BN + ReLU (indices 0..6 of the state dict);
    ``banch1`` = dw 3x3 + BN, 1x1 + BN + ReLU (indices 0..4).
    """

    def __init__(self, cin: int, cout: int, stride: int, first: bool) -> None:
        super().__init__()
        half = cout // 2
        self.first = first
        inner = cin if first else half
        if first:
            self.banch1 = nn.Sequential(_dw(cin, stride), _bn(cin), _pw(cin, half), _bn(half),
                                        nn.ReLU(inplace=True))
        elif cin != cout or stride != 1:
            raise ValueError("a split unit keeps its width and resolution")
        self.banch2 = nn.Sequential(_pw(inner, half), _bn(half), _dw(half, stride), _bn(half),
                                    _pw(half, half), _bn(half), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.first:
            out = torch.cat([self.banch1(x), self.banch2(x)], dim=1)
        else:
            c = x.shape[1] // 2
            out = torch.cat([x[:, :c], self.banch2(x[:, c:])], dim=1)
        return channel_shuffle(out, 2)


class AuthorsBackbone(nn.Module):
    """``network.*``: stem + stage_2_1 .. stage_5_1 (stride 8 out, 256 channels)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Sequential(nn.Conv2d(3, STEM_WIDTH, 3, 2, 1, bias=False),
                                   _bn(STEM_WIDTH), nn.ReLU(inplace=True))
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        cin = STEM_WIDTH
        for s, width in enumerate(STAGE_WIDTHS):
            units = [AuthorsShuffleUnit(cin if u == 0 else width, width,
                                        2 if (s == 0 and u == 0) else 1, u == 0)
                     for u in range(UNITS_PER_STAGE)]
            setattr(self, f"stage_{s + 2}_1", nn.Sequential(*units))
            cin = width

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.conv1(x))
        for s in range(len(STAGE_WIDTHS)):
            x = getattr(self, f"stage_{s + 2}_1")(x)
        return x


class AuthorsKPNet(nn.Module):
    """The authors' UGV-KPNet*: BGR ``x / 256 - 0.5`` in; (heatmaps (N, 5), pafs (N, 8)) out, in
    THEIR channel order, at stride 8."""

    def __init__(self) -> None:
        super().__init__()
        self.network = AuthorsBackbone()
        self.paf = nn.Conv2d(STAGE_WIDTHS[-1], 8, 1)
        self.heatmap = nn.Conv2d(STAGE_WIDTHS[-1], 5, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.network(x)
        return self.heatmap(f), self.paf(f)


def load_authors_model(checkpoint: str | Path) -> AuthorsKPNet:
    """The checkpoint's network (eval mode), loaded with ``strict=True`` after stripping
    ``module.``."""
    sd = torch.load(str(checkpoint), map_location="cpu", weights_only=True)
    if isinstance(sd, dict) and "state_dict" in sd and not any(k.endswith("weight") for k in sd):
        sd = sd["state_dict"]
    sd = {(k[len("module."):] if k.startswith("module.") else k): v for k, v in sd.items()}
    model = AuthorsKPNet()
    model.load_state_dict(sd, strict=True)
    return model.eval()


class AuthorsContract(nn.Module):
    """Our ONNX contract around :class:`AuthorsKPNet`.

    In: "image" (N, 3, H, W) float32, RGB, ``(v / 255 - MEAN_RGB) / STD_RGB`` (the runtime's
    letterbox blob). Out: (heatmaps (N, 5, H/8, W/8) k1..k4 + background,
    pafs (N, 8, H/8, W/8) (x, y) of k1->k2, k2->k3, k3->k4, k4->k1).
    """

    def __init__(self, net: AuthorsKPNet) -> None:
        super().__init__()
        self.net = net
        mean = torch.tensor(MEAN_RGB, dtype=torch.float32)
        std = torch.tensor(STD_RGB, dtype=torch.float32)
        # their BGR channel b = v_b / 256 - 0.5 with v = 255 (ours * std + mean), v_b = v_(2-b)
        scale = (255.0 * std / 256.0).flip(0)
        shift = (255.0 * mean / 256.0 - 0.5).flip(0)
        self.register_buffer("in_scale", scale.reshape(1, 3, 1, 1), persistent=False)
        self.register_buffer("in_shift", shift.reshape(1, 3, 1, 1), persistent=False)
        paf_idx = [2 * p + k for p in PAF_FROM for k in (0, 1)]
        paf_sign = [s for s in PAF_SIGN for _ in (0, 1)]
        self.register_buffer("hm_idx", torch.tensor(HEATMAP_FROM, dtype=torch.long),
                             persistent=False)
        self.register_buffer("paf_idx", torch.tensor(paf_idx, dtype=torch.long),
                             persistent=False)
        self.register_buffer("paf_sign", torch.tensor(paf_sign).reshape(1, 8, 1, 1),
                             persistent=False)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = image.flip(1) * self.in_scale + self.in_shift
        hm, paf = self.net(x)
        return hm.index_select(1, self.hm_idx), paf.index_select(1, self.paf_idx) * self.paf_sign


def export_authors(checkpoint: str | Path, out: str | Path, opset: int = 17,
                   input_hw: tuple[int, int] = (360, 640)) -> dict[str, float]:
    """Rebuild, wrap and export to ``out`` through :func:`recovery.kpnet.export.export_onnx`
    (checker, torch-vs-onnxruntime comparison at 360 x 640 and a smaller size)."""
    from recovery.kpnet.export import export_onnx

    wrapper = AuthorsContract(load_authors_model(checkpoint)).eval()
    meta = {"variant": VARIANT, "source": SOURCE, "licence": LICENCE,
            "input_format": "our contract: RGB (v/255 - mean)/std; converted in-graph to the "
                            "checkpoint's BGR v/256 - 0.5",
            "channel_order": "identity: heatmaps k1..k4, background = their channels 0..4; pafs "
                             "k1->k2 .. k4->k1 = their pairs 0..3, no sign change; a half "
                             "turn (front/rear) is not ruled out by the real frames"}
    return export_onnx(wrapper, out, input_hw, opset=opset, dynamic=True, metadata=meta)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m recovery.kpnet.authors",
                                description="Export the authors' UGV-KPNet* checkpoint to ONNX "
                                            "under our model contract.")
    p.add_argument("--checkpoint", required=True, help="robotkp_UGVPoseNet_v0.6_best.pth")
    p.add_argument("--out", required=True, help="output .onnx")
    p.add_argument("--opset", type=int, default=17)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    diffs = export_authors(a.checkpoint, a.out, a.opset)
    print({k: float(f"{v:.3g}") for k, v in diffs.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
