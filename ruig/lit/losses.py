"""The restorer's loss terms: ``model.losses`` maps a term's name to its weight.

A pixel term is a function ``(restored, clean) -> scalar`` of two (B, 3, H, W) sRGB batches
in [0, 1], registered in :data:`PIXEL_TERMS`; adding one is a function here and its name in
a config. Two terms need more than the two images and are computed by the module
(:class:`ruig.lit.module.RestorerModule`): ``gan`` (the conditional GAN's generator term,
which needs ``model.discriminator``), ``veil`` (an auxiliary head that predicts the
render's open-water colour, which needs the affine restorer's global branch) and
``real_colour`` (:func:`real_colour`, on restored real degraded photographs that come with
each batch: ``data.unpaired_dirs``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import kornia
import torch
import torch.nn.functional as F

from ruig.errors import InvalidParameterError
from ruig.metrics.common import lab_statistics


def l1(fake: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean absolute sRGB difference (pix2pix's L1 term)."""
    return F.l1_loss(fake, y)


def ssim(fake: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 with an 11 px window (kornia)."""
    return kornia.losses.ssim_loss(fake, y, window_size=11)


def to_lab(v: torch.Tensor) -> torch.Tensor:
    """CIELab (D65) of an sRGB batch, clamped to [0, 1] first (kornia)."""
    return kornia.color.rgb_to_lab(v.clamp(0, 1))


# The CIELab terms take the two batches in CIELab: :func:`pixel_loss` converts them once
# for all of them. Their sRGB forms (``lab``, ``stats``, ``colours``) convert, then call these.
def _lab_l1(lab_fake: torch.Tensor, lab_y: torch.Tensor) -> torch.Tensor:
    return F.l1_loss(lab_fake, lab_y) / 100.0


def _stats(lab_fake: torch.Tensor, lab_y: torch.Tensor) -> torch.Tensor:
    return (lab_statistics(lab_fake) - lab_statistics(lab_y)).abs().mean() / 100.0


def _colours(lab_fake: torch.Tensor, lab_y: torch.Tensor) -> torch.Tensor:
    ab_fake, ab_y = lab_fake[:, 1:], lab_y[:, 1:]
    centred = (ab_fake - ab_fake.mean((-2, -1), keepdim=True)) - (ab_y - ab_y.mean((-2, -1), keepdim=True))
    return centred.abs().mean() / 100.0


def lab(fake: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean absolute CIELab (D65) difference over 100: colour errors weighted as the eye (and
    CIEDE2000) weighs them, where sRGB L1 underweights casts in dark areas."""
    return _lab_l1(to_lab(fake), to_lab(y))


def stats(fake: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-image mean chroma C* and L* spread against the target's, over 100: a per-pixel
    loss lets a restorer that is unsure of the cast hedge towards grey and flat; this one
    does not."""
    return _stats(to_lab(fake), to_lab(y))


def colours(fake: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference of the CIELab a*, b* of each pixel from its image's mean a*,
    b*, against the target's, over 100: the colours' differences from one another, whatever
    cast the image keeps. Where a restorer is unsure of the cast, an error in it costs here
    nothing and contracting every colour towards grey (which ``l1`` and ``lab`` reward then)
    costs in full; so a red subject is scored on staying red against its surroundings."""
    return _colours(to_lab(fake), to_lab(y))


#: The CIELab terms by name, on batches already in CIELab.
LAB_TERMS = {"lab": _lab_l1, "stats": _stats, "colours": _colours}


PIXEL_TERMS: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "l1": l1, "ssim": ssim, "lab": lab, "stats": stats, "colours": colours}
#: Terms the module computes itself (see the module docstring).
MODULE_TERMS = ("gan", "veil", "real_colour", "real_cast_free")
#: The terms on restored real degraded crops (``batch["real"]``), by name.
REAL_TERMS = ("real_colour", "real_cast_free")

#: The open water's class code in ``real_classes`` (SUIM's black).
_OPEN_WATER = 0


def real_colour(restored: torch.Tensor, classes: torch.Tensor, reference: torch.Tensor,
                min_pixels: int = 64) -> torch.Tensor:
    """The real-colour term on restored real photographs, which have no reference: per SUIM
    class in the batch (``classes`` (B, H, W), codes 0-7, -1 unlabelled), the mean CIELab
    a*, b* of the batch's restored pixels of that class against clean photographs' (the
    ``reference`` (8, 3) of chroma, a*, b* per class; NaN: not shown), and for every class
    but open water also their mean chroma against the clean one, over 100; the mean over the
    classes present (at least ``min_pixels`` pixels). Pooled over the batch, so one
    photograph may be more or less colourful than the clean mean; a restorer that greys
    every subject, or turns open water grey, pays, and so does one that keeps the water's
    cast on the subjects to make them colourful (their mean a*, b* move off the clean
    photographs'). Written by hand: no library scores colours per semantic class."""
    lab = to_lab(restored)
    chroma = (lab[:, 1:].pow(2).sum(1) + 1e-6).sqrt()  # (B, H, W)
    terms = []
    for k in range(8):
        m = classes == k
        if int(m.sum()) < min_pixels or not bool(torch.isfinite(reference[k, :3]).all()):
            continue
        term = (lab[:, 1][m].mean() - reference[k, 1]).abs() + (lab[:, 2][m].mean() - reference[k, 2]).abs()
        if k != _OPEN_WATER:
            term = term + (chroma[m].mean() - reference[k, 0]).abs()
        terms.append(term)
    if not terms:
        return restored.sum() * 0.0
    return torch.stack(terms).mean() / 100.0


def real_cast_free(restored: torch.Tensor, classes: torch.Tensor, reference: torch.Tensor,
                   degraded: torch.Tensor | None = None, min_pixels: int = 64,
                   water_chroma_min: float = 0.6) -> torch.Tensor:
    """:func:`real_colour` with the cast taken out of the subjects: each restored pixel's
    a*, b* is taken from its crop's mean a*, b*, and per class but open water the batch's mean
    of these and their mean length (the cast-free chroma) are pulled to clean photographs'
    (``reference`` (8, 6), columns 3-5, measured the same way). A restorer that keeps the
    water's cast pays nothing for the cast and gains nothing by it; one that greys a red fish
    against its reef pays.

    Open water keeps its own hue: with ``degraded`` (the crops before restoration), each
    crop's restored open-water mean a*, b* is scored against the input's, by its departure
    across the input's hue (Lab units) and by how far its chroma along that hue falls below
    ``water_chroma_min`` of the input's. A blue sea stays blue, a green one green, neither
    turns grey, and none is pulled to clean photographs' average water, which is bluer than
    a green sea. Without ``degraded``: :func:`real_colour`'s absolute a*, b*.
    Written by hand, as :func:`real_colour`."""
    lab = to_lab(restored)
    rel = lab[:, 1:] - lab[:, 1:].mean(dim=(2, 3), keepdim=True)  # (B, 2, H, W)
    chroma_rel = (rel.pow(2).sum(1) + 1e-6).sqrt()
    terms = []
    for k in range(8):
        m = classes == k
        if k == _OPEN_WATER and degraded is not None:
            term = _water_hue_kept(lab, to_lab(degraded), m, min_pixels, water_chroma_min)
            if term is not None:
                terms.append(term)
            continue
        cols = slice(0, 3) if k == _OPEN_WATER else slice(3, 6)
        if int(m.sum()) < min_pixels or not bool(torch.isfinite(reference[k, cols]).all()):
            continue
        if k == _OPEN_WATER:
            term = (lab[:, 1][m].mean() - reference[k, 1]).abs() + (lab[:, 2][m].mean() - reference[k, 2]).abs()
        else:
            term = ((rel[:, 0][m].mean() - reference[k, 4]).abs() + (rel[:, 1][m].mean() - reference[k, 5]).abs()
                    + (chroma_rel[m].mean() - reference[k, 3]).abs())
        terms.append(term)
    if not terms:
        return restored.sum() * 0.0
    return torch.stack(terms).mean() / 100.0


def _water_hue_kept(lab: torch.Tensor, lab_in: torch.Tensor, water: torch.Tensor, min_pixels: int,
                    chroma_min: float) -> torch.Tensor | None:
    """Per crop with enough open water: the restored water's mean a*, b* (u) against the
    input's (v): |u x v/|v|| (off the input's hue) + relu(chroma_min |v| - u . v/|v|)
    (too little colour along it); the mean over such crops, None without any."""
    out = []
    for b in range(lab.shape[0]):
        m = water[b]
        if int(m.sum()) < min_pixels:
            continue
        u = lab[b, 1:][:, m].mean(dim=1)
        v = lab_in[b, 1:][:, m].mean(dim=1).detach()
        n = v.norm()
        if float(n) < 2.0:  # grey water in the input: no hue to keep
            continue
        d = v / n
        across = (u[0] * d[1] - u[1] * d[0]).abs()
        along = u @ d
        out.append(across + torch.relu(chroma_min * n - along))
    return torch.stack(out).mean() if out else None


def check_losses(losses: Mapping) -> dict[str, float]:
    """``losses`` as ``{name: weight}`` with the zero-weight terms dropped, or a one-line
    error for an unknown name or a weight that is not a finite number >= 0."""
    if not isinstance(losses, Mapping) or not losses:
        raise InvalidParameterError(f"model.losses must map loss names to weights, got {losses!r}")
    out = {}
    for name, weight in losses.items():
        if name not in PIXEL_TERMS and name not in MODULE_TERMS:
            raise InvalidParameterError(f"model.losses: unknown term {name!r}; valid choices: "
                                        f"{', '.join((*PIXEL_TERMS, *MODULE_TERMS))}")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not 0 <= weight < float("inf"):
            raise InvalidParameterError(f"model.losses.{name} must be a weight >= 0, got {weight!r}")
        if weight > 0:
            out[name] = float(weight)
    if not out:
        raise InvalidParameterError("model.losses: every weight is 0 (nothing to train)")
    return out


def pixel_loss(losses: Mapping[str, float], fake: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """The weighted sum of the pixel terms in ``losses`` (checked), and each term by name."""
    terms = {name: PIXEL_TERMS[name](fake, y) for name in losses if name in PIXEL_TERMS and name not in LAB_TERMS}
    if any(name in LAB_TERMS for name in losses):  # one CIELab conversion for all of them
        lab_fake, lab_y = to_lab(fake), to_lab(y)
        terms.update({name: LAB_TERMS[name](lab_fake, lab_y) for name in losses if name in LAB_TERMS})
    total = sum((losses[name] * value for name, value in terms.items()), torch.zeros((), device=fake.device))
    return total, {f"loss_{name}": value for name, value in terms.items()}
