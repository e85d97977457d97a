"""MSE loss over every prediction stage with background sampling (the paper's loss).

Per pixel of the output grid, a pixel counts when it is foreground (some corner target > 0 or
some PAF target non-zero) or when it is drawn among the sampled background pixels (a share
``bg_fraction`` of them: the paper starts at 5 % and adds 2 % per epoch until all count).
Loss = sum over stages of
    mean_counted((hm - hm_t)^2) * w_hm + mean_counted((paf - paf_t)^2) * w_paf
with w_hm = 1 and w_paf = 0.1; means are over counted pixels and channels.
"""

from __future__ import annotations

import torch


def background_fraction(epoch: int, start: float = 0.05, step: float = 0.02) -> float:
    """Share of background pixels counted in epoch ``epoch`` (0-based), capped at 1."""
    if epoch < 0:
        raise ValueError(f"epoch must be >= 0, got {epoch}")
    return float(min(1.0, start + step * epoch))


def pixel_mask(hm_t: torch.Tensor, paf_t: torch.Tensor, bg_fraction: float,
               generator: torch.Generator | None = None) -> torch.Tensor:
    """(N, 1, h, w) float mask of the counted pixels."""
    if not 0.0 <= bg_fraction <= 1.0:
        raise ValueError(f"bg_fraction must be in [0, 1], got {bg_fraction}")
    fg = (hm_t[:, :4].sum(1, keepdim=True) > 0) | (paf_t.abs().sum(1, keepdim=True) > 0)
    if bg_fraction >= 1.0:
        return torch.ones_like(fg, dtype=hm_t.dtype)
    r = torch.rand(fg.shape, generator=generator, device=fg.device)
    return (fg | (r < bg_fraction)).to(hm_t.dtype)


def kpnet_loss(outputs: list[tuple[torch.Tensor, torch.Tensor]], hm_t: torch.Tensor,
               paf_t: torch.Tensor, bg_fraction: float = 1.0, w_hm: float = 1.0,
               w_paf: float = 0.1, generator: torch.Generator | None = None
               ) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss (scalar tensor) and its parts {"hm", "paf"} of the LAST stage (floats)."""
    if not outputs:
        raise ValueError("outputs is empty")
    mask = pixel_mask(hm_t, paf_t, bg_fraction, generator)
    n = mask.sum().clamp_min(1.0)
    total = hm_t.new_zeros(())
    parts: dict[str, float] = {}
    for hm, paf in outputs:
        if hm.shape != hm_t.shape or paf.shape != paf_t.shape:
            raise ValueError(f"output shapes {tuple(hm.shape)}, {tuple(paf.shape)} differ from "
                             f"targets {tuple(hm_t.shape)}, {tuple(paf_t.shape)}")
        l_hm = (((hm.float() - hm_t) ** 2) * mask).sum() / (n * hm_t.shape[1])
        l_paf = (((paf.float() - paf_t) ** 2) * mask).sum() / (n * paf_t.shape[1])
        total = total + w_hm * l_hm + w_paf * l_paf
        parts = {"hm": float(l_hm.detach()), "paf": float(l_paf.detach())}
    return total, parts
