"""A compact restorer that predicts smooth per-pixel colour transforms instead of pixels.

The revised image formation model is affine per pixel in linear RGB: ``I = T(r) J + B(r)``,
so its inverse ``J = (I - B) / T`` is an affine map whose coefficients vary with range, i.e.
smoothly over most of an image. :class:`AffineRestorer` predicts such maps: a small CNN sees
the photograph at a low working resolution (short side ``work_size``), with a global branch
for the water's overall cast, and outputs a 3x4 colour transform for every cell of a grid
at a quarter of that resolution. The grid is upsampled bilinearly to the photograph's own
resolution and applied to its linear RGB, and the result is sRGB-encoded.

What follows from the design: the output keeps every edge and texture of the input (it is
the input times a smooth field), so no checkerboard, GAN texture or tiling seams can appear;
any image size runs in one pass, and the cost at full resolution is one multiply-add per
channel. Written by hand: no library ships this network (HDRNet, Gharbi et al. 2017, is the
closest published design; this one has no bilateral grid).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ruig.baselines import gray_world_gains
from ruig.errors import InvalidParameterError
from ruig.nn.affine_kernel import apply_u8
from ruig.nn.transforms import apply_transforms, blur_transforms, u8_to_tensor, work_shape
from ruig.render.functional import linear_to_srgb, srgb_to_linear

__all__ = ["AffineRestorer", "apply_transforms", "blur_transforms", "u8_to_tensor", "work_shape"]


def _block(c_in: int, c_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1), nn.LeakyReLU(0.2, True),
                         nn.Conv2d(c_out, c_out, 3, 1, 1), nn.LeakyReLU(0.2, True))


def _bounded(d: torch.Tensor, limit: float) -> torch.Tensor:
    """Cross terms ``d`` bounded softly to +-``limit`` (``limit tanh(d / limit)``); 0 removes them."""
    return limit * torch.tanh(d / limit) if limit > 0 else torch.zeros_like(d)


class AffineRestorer(nn.Module):
    """(B, 3, H, W) sRGB in [0, 1] -> restored sRGB in [0, 1], any H, W >= 1.

    ``width``: channels of the first level (the four levels have width x 1, 2, 4, 8).
    ``work_size``: short side at which the network looks at the image.
    ``cross_limit``: a bound on the cross terms, which mix the channels (``c tanh(d / c)``);
    0 keeps each transform diagonal (a gain and an offset per channel, the form of the revised
    model's inverse ``(I - B) / T``); None leaves them free. With ``mixing`` "global" or
    "physics" it bounds the cross terms of the image's one 3x4 transform (the cells have none):
    0 leaves a white balance, a gain and an offset per channel for the whole photograph.
    ``smooth``: the standard deviation, in grid cells, of a Gaussian blur of the transforms over
    the grid (kornia; replicated borders) before they are applied; 0 applies them as predicted.
    ``mixing``: where the channels may mix. ``"local"``: every cell's 3x4 transform is free.
    ``"global"``: every cell has a gain and an offset per channel only (the revised model's
    inverse, which varies with range), followed by one 3x4 transform for the whole image from
    the global branch (a colour correction, as a camera's colour matrix is), so no cell can
    mix the channels differently from the rest of the photograph.
    ``"physics"``: the revised model's inverse itself. The global branch predicts the water of
    the photograph (an attenuation ``beta_D`` and a backscatter coefficient ``beta_B`` per
    channel, and the veiling light ``B_inf``, linear RGB) and the image's 3x4 transform as
    ``"global"`` does; every cell predicts only two numbers, a range ``r >= 0`` (in units that
    the betas share) and a grey exposure ``s``: ``J = M (e^s e^(beta_D r) (I - B_inf (1 -
    e^(-beta_B r)))) + m``. A cell can then change its colour only along the one curve that the
    water draws with range, and not to its own colour's opposite: a region that fills the
    cell with one colour (a red coral, a golden propeller) cannot be balanced to grey by a
    local gain, as the free per-channel gains of ``"global"`` can.
    ``prebalance``: the network sees, and its transforms act on, the photograph after a
    gray-world balance of its working copy (:func:`ruig.baselines.gray_world_gains`, linear
    RGB) of this strength (0-1, the gains' exponent; true is 1, false 0), composed into the
    transforms (``T(D x) = (T D) x``): a restorer that predicts nothing leaves the balanced
    photograph, and what it learns is the rest (the haze, the light that varies with range,
    what gray world gets wrong).

    >>> net = AffineRestorer(width=8, work_size=32)
    >>> x = torch.rand(2, 3, 40, 70)
    >>> bool(torch.allclose(net(x), x, atol=1e-5))  # starts as the identity
    True
    """

    MIXINGS = ("local", "global", "physics")

    def __init__(self, width: int = 32, work_size: int = 128, cross_limit: float | None = None, smooth: float = 0.0,
                 mixing: str = "local", prebalance: float = 0.0):
        super().__init__()
        if width < 1 or work_size < 16:
            raise InvalidParameterError(f"width must be >= 1 and work_size >= 16, got {width}, {work_size}")
        if cross_limit is not None and not (isinstance(cross_limit, (int, float)) and cross_limit >= 0):
            raise InvalidParameterError(f"cross_limit must be null or a number >= 0, got {cross_limit!r}")
        if not (isinstance(smooth, (int, float)) and smooth >= 0):
            raise InvalidParameterError(f"smooth must be a number >= 0 (grid cells), got {smooth!r}")
        if mixing not in self.MIXINGS:
            raise InvalidParameterError(f"mixing must be one of {', '.join(self.MIXINGS)}, got {mixing!r}")
        if not (isinstance(prebalance, (bool, int, float)) and 0.0 <= prebalance <= 1.0):
            raise InvalidParameterError(f"prebalance must be a strength in [0, 1] (or true / false), got {prebalance!r}")
        self.width, self.work_size, self.smooth, self.mixing = int(width), int(work_size), float(smooth), mixing
        self.prebalance = float(prebalance)
        self.cross_limit = None if cross_limit is None else float(cross_limit)
        w = self.width
        self.global_width = 8 * w  # features of the global branch (coefficients(with_global=True))
        self.enc = nn.ModuleList([_block(3, w, 2), _block(w, 2 * w, 2), _block(2 * w, 4 * w, 2), _block(4 * w, 8 * w, 2)])
        self.global_mlp = nn.Sequential(nn.Linear(8 * w, 8 * w), nn.LeakyReLU(0.2, True), nn.Linear(8 * w, 8 * w))
        self.dec3 = _block(8 * w + 4 * w, 4 * w, 1)  # at 1/8
        self.dec2 = _block(4 * w + 2 * w, 2 * w, 1)  # at 1/4
        self.head = nn.Conv2d(2 * w, 2 if mixing == "physics" else 12, 3, 1, 1)  # physics: range, exposure
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        if mixing != "local":  # one 3x4 colour transform per image, from the global features
            self.mix_head = nn.Linear(8 * w, 12)
            nn.init.zeros_(self.mix_head.weight)
            nn.init.zeros_(self.mix_head.bias)
        if mixing == "physics":  # the water: beta_D, B_inf, beta_B (3 each)
            self.water_head = nn.Linear(8 * w, 9)
            nn.init.zeros_(self.water_head.weight)
            nn.init.zeros_(self.water_head.bias)

    downsample_factor = 1  # any input size (the working copy is resized internally) ...
    whole_image = True  # ... in one pass, never tiled
    io_range = (0.0, 1.0)  # sRGB in and out as they are (ruig.nn.registry.Restorer)

    def coefficients(self, x: torch.Tensor, with_global: bool = False):
        """The 3x4 transforms (B, 3, 4, h, w) on the quarter-resolution grid of the working copy;
        ``with_global``: also the global branch's features (B, 8 * width), for auxiliary heads."""
        h, w = work_shape(*x.shape[-2:], self.work_size)
        small = F.interpolate(x, (h, w), mode="bilinear", antialias=True, align_corners=False)
        balance = None
        if self.prebalance:
            lin = srgb_to_linear(small.clamp(0, 1))
            balance = gray_world_gains(lin).pow(self.prebalance)  # (B, 3, 1, 1)
            small = linear_to_srgb((lin * balance).clamp(0, 1))
        coeffs, g = self._coefficients(small)
        if balance is not None:  # T applied to D x is (T D) x: the gains scale the columns
            coeffs = torch.cat([coeffs[:, :, :3] * balance.view(-1, 1, 3, 1, 1), coeffs[:, :, 3:]], 2)
        if self.smooth > 0:
            coeffs = blur_transforms(coeffs, self.smooth)
        return (coeffs, g) if with_global else coeffs

    def _coefficients(self, x: torch.Tensor):
        """(transforms, global features) of the working copy ``x``, before the blur."""
        f = x * 2 - 1
        skips = []
        for level in self.enc:
            f = level(f)
            skips.append(f)
        g = self.global_mlp(f.mean(dim=(-2, -1)))
        f = f + g[..., None, None]
        f = F.interpolate(f, size=skips[2].shape[-2:], mode="bilinear", align_corners=False)
        f = self.dec3(torch.cat([f, skips[2]], 1))
        f = F.interpolate(f, size=skips[1].shape[-2:], mode="bilinear", align_corners=False)
        d = self.head(self.dec2(torch.cat([f, skips[1]], 1)))
        if self.mixing == "physics":
            return self._compose_global(self._water_inverse(d, self.water_head(g)), g)
        b, _, gh, gw = d.shape
        d = d.view(b, 3, 4, gh, gw)
        # Diagonal gains as exponentials (they span orders of magnitude in deep water), the
        # cross terms and offsets as they are; all zeros is the identity.
        diagonal = torch.eye(3, 4, dtype=torch.bool, device=x.device)[None, :, :, None, None]
        coeffs = torch.where(diagonal, d.exp(), d)
        # the gains and the offsets (column 3); the rest are the cross terms
        keep = diagonal | (torch.arange(4, device=x.device) == 3)[None, None, :, None, None]
        if self.mixing == "global":  # local: a gain and an offset per channel
            return self._compose_global(torch.where(keep, coeffs, 0), g)
        if self.cross_limit is not None:  # the gains and the offsets stay as they are
            coeffs = torch.where(keep, coeffs, _bounded(d, self.cross_limit))
        return coeffs, g

    def _compose_global(self, local: torch.Tensor, g: torch.Tensor):
        """Per-cell diagonal transforms ``local`` (gain D, offset o) followed by the image's one
        transform (M, m) from the global features: M (D x + o) + m = (M D) x + (M o + m),
        composed into one 3x4 per cell."""
        t = self.mix_head(g).view(-1, 3, 4)
        cross = t[:, :, :3]
        if self.cross_limit is not None:  # bounded cross terms of the image's matrix; 0: a white balance
            off = ~torch.eye(3, dtype=torch.bool, device=t.device)
            cross = torch.where(off, _bounded(cross, self.cross_limit), cross)
        mat = torch.eye(3, dtype=t.dtype, device=t.device) + cross
        coeffs = torch.einsum("bij,bjkhw->bikhw", mat, local)
        coeffs[:, :, 3] += t[:, :, 3, None, None]
        return coeffs, g

    @staticmethod
    def _water_inverse(d: torch.Tensor, water: torch.Tensor) -> torch.Tensor:
        """``mixing="physics"``: per-cell (range r, grey exposure s) maps ``d`` (B, 2, h, w) and
        the image's water ``water`` (B, 9) -> the diagonal transforms (B, 3, 4, h, w) of
        ``e^s e^(beta_D r) (I - B_inf (1 - e^(-beta_B r)))``, with r = softplus(d_0) >= 0,
        beta_B = softplus(water_6:9) > 0, and beta_D = water_0:3 and B_inf = water_3:6 as they
        are (the image's white balance and exposure, which the renders also draw, absorb their
        sign). All-zero outputs are the identity, with a gradient for every output but r, whose
        own follows as soon as beta_D or B_inf leave 0."""
        r = F.softplus(d[:, :1])[:, None]  # (B, 1, 1, h, w)
        s = d[:, 1:2, None]
        beta_d = water[:, 0:3, None, None, None]  # (B, 3, 1, 1, 1)
        b_inf = water[:, 3:6, None, None, None]
        beta_b = F.softplus(water[:, 6:9])[:, :, None, None, None]
        gain = torch.exp(beta_d * r + s)  # (B, 3, 1, h, w)
        offset = -gain * b_inf * -torch.expm1(-beta_b * r)
        eye = torch.eye(3, dtype=d.dtype, device=d.device)[None, :, :, None, None]
        return torch.cat([eye * gain, offset], 2)

    #: Pixels per band when the transforms are applied at full resolution (:func:`apply_transforms`).
    band_pixels = 1 << 22

    def apply_coefficients(self, x: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
        """:func:`apply_transforms` of ``coeffs`` to ``x``, in bands of :attr:`band_pixels`."""
        return apply_transforms(x, coeffs, self.band_pixels)

    @torch.no_grad()
    def restore_u8(self, image, coeffs: torch.Tensor | None = None, out=None):
        """An 8-bit (H, W, 3) numpy image restored to 8 bits in one pass on the CPU (the C
        kernel of :mod:`ruig.nn.affine_kernel`); the same as ``forward`` then rounding, within
        one level. ``coeffs``: transforms (3, 4, gh, gw) to apply instead of this image's own
        (a video's smoothed ones)."""
        if coeffs is None:
            coeffs = self.coefficients(u8_to_tensor(image).to(next(self.parameters()).device))[0]
        return apply_u8(image, coeffs, out=out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4 or x.shape[1] != 3:
            raise InvalidParameterError(f"input must be (B, 3, H, W), got {tuple(x.shape)}")
        return self.apply_coefficients(x, self.coefficients(x))

    def extra_repr(self) -> str:
        n = sum(p.numel() for p in self.parameters())
        options = "" if self.cross_limit is None else f", cross_limit={self.cross_limit:g}"
        options += f", smooth={self.smooth:g}" if self.smooth else ""
        options += f", mixing={self.mixing}" if self.mixing != "local" else ""
        options += f", prebalance={self.prebalance:g}" if self.prebalance else ""
        return f"width={self.width}, work_size={self.work_size}{options}, parameters={n:,} ({math.ceil(n * 4 / 2**20)} MiB fp32)"
