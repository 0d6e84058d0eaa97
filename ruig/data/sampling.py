"""Per-sample rendering parameters, drawn from an explicit generator seeded by
(seed, epoch, index): replayable, and independent of worker count, order and DDP ranks.

Sampling realism: NYU rooms at 1.5-10 m are pure veil in turbid water,
so a range scale is drawn per sample such that the scene's median optical depth
``c(550 nm) * r`` falls in ``optical_depth`` (log-uniform); and (water type, vertical depth)
pairs whose green vertical transmission is below ``min_t_vertical`` are never drawn.
Set both to ``None`` to reproduce the paper's plain grid on unscaled depth.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property, lru_cache

import numpy as np
import torch

from ruig.errors import InvalidParameterError
from ruig.optics.lut import get_lut
from ruig.optics.spectra import WATER_TYPES, check_camera, check_water_type, water_spectra

#: ``metadata`` of an optional sampled parameter (a range field of :class:`SamplerConfig`):
#: the sampler emits its key only where its range is not (0, 0), so a run that leaves it
#: off carries no such key and renders as before (the CPU kernel included). Its value is
#: drawn either way, so switching it on changes no other parameter of any sample.
OPTIONAL = {"optional": True}

#: A grid of 20 discrete vertical depths (1-20 m, 1 m apart) for the paper-style 10 x 20 set.
PAPER_DEPTHS_M = tuple(float(d) for d in range(1, 21))


@dataclass(frozen=True)
class SamplerConfig:
    """What to draw. Pairs ``(lo, hi)`` are ranges; ``lo == hi`` fixes a value.
    ``discrete_depths_m``, when given, replaces the ``depth_m`` range."""

    water_types: tuple[str, ...] = WATER_TYPES
    # Defaults matched to real photographs (scripts/realism_stats.py against real_underwater/:
    # per-image contrast, lightness and chromaticity); before: depth 0.5-20 m, optical
    # depth 0.2-3, exposure 0.10-0.25, which gave renders half as contrasted as real ones.
    depth_m: tuple[float, float] = (1.0, 15.0)
    discrete_depths_m: tuple[float, ...] | None = None
    cameras: tuple[str, ...] = ("nikon_d90",)
    k_veil: tuple[float, float] = (1.0, 1.0)
    optical_depth: tuple[float, float] | None = (0.05, 1.2)
    min_t_vertical: float | None = 0.01
    exposure_target: tuple[float, float] = (0.08, 0.25)
    # True: exposure_target is a factor of the clean scene's own mean grey level (the
    # dataset multiplies it in, UnderwaterDataset), so a render keeps about the brightness of
    # its scene: a camera exposing for the subject rather than for a fixed mean.
    exposure_relative: bool = False
    wb_log_sigma: float = 0.05
    noise_shot: tuple[float, float] = (0.0, 0.002)
    noise_read: tuple[float, float] = (0.0, 0.004)
    medium_sigma: tuple[float, float] = field(default=(0.0, 0.0), metadata=OPTIONAL)  # log-std of the medium field
    forward_scatter_px_per_m: tuple[float, float] = field(default=(0.0, 0.0), metadata=OPTIONAL)  # blur per metre of range
    # A lamp at the camera (Stages.artificial_light): with probability lamp_prob a sample is
    # lit also by it, giving a share drawn from lamp_share of the light; otherwise share 0.
    lamp_share: tuple[float, float] = field(default=(0.0, 0.0), metadata=OPTIONAL)
    lamp_prob: float = 1.0
    # The share of the sensor noise's variance common to a pixel's three channels (noise in
    # lightness rather than colour, as a camera's chroma denoising leaves it); (0, 0): none.
    noise_shared: tuple[float, float] = field(default=(0.0, 0.0), metadata=OPTIONAL)
    # Mild water: with probability mild_prob a sample's vertical depth is drawn from
    # mild_depth_m and its optical depth (log-uniform) from mild_optical_depth instead, so
    # that a restorer also learns to leave alone what needs little (shallow, clear, close).
    mild_prob: float = 0.0
    mild_depth_m: tuple[float, float] = (0.5, 3.0)
    mild_optical_depth: tuple[float, float] = (0.02, 0.15)

    @cached_property
    def omitted_keys(self) -> frozenset[str]:
        """The keys samples do not carry: each optional parameter whose range is (0, 0), with
        its companions (``medium_seed`` goes with ``medium_sigma``). Worked out once per config."""
        off = {f.name for f in fields(self) if f.metadata.get("optional") and getattr(self, f.name)[1] <= 0}
        return frozenset(off | {k for k, owner in _COMPANION_OF.items() if owner in off})

    @classmethod
    def from_mapping(cls, values: dict, ignore: tuple[str, ...] = ("stages",)) -> "SamplerConfig":
        """A config from plain values (a Hydra ``physics`` group): every field from the key of
        its name (defaults for the others; :meth:`__post_init__` checks and normalises them);
        a key that is no field (nor in ``ignore``) is an error naming it. A new sampled
        parameter is then one field here: the config group takes its key and default from
        :func:`physics_defaults`."""
        names = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(names) - set(ignore))
        if unknown:
            raise InvalidParameterError(f"physics has no sampled parameter {unknown[0]!r}; "
                                        f"known: {', '.join(names)}")
        try:  # checked and normalised in __post_init__; the message names the config key
            return cls(**{k: v for k, v in values.items() if k in names})
        except InvalidParameterError as err:
            raise InvalidParameterError(f"physics.{err}") from None

    def __post_init__(self):
        """Every value checked and normalised (floats, tuples), each error one line naming
        the key: the ranges ``(lo, hi)`` with 0 <= lo <= hi, the scalars >= 0, the names."""
        for f in fields(self):
            value, kind = getattr(self, f.name), str(f.type)
            if value is None and "None" in kind:
                continue
            if kind == "bool":
                if not isinstance(value, bool):
                    raise InvalidParameterError(f"{f.name} must be true or false, got {value!r}")
                continue
            if kind.startswith("tuple[float, float]"):
                value = _range(f.name, value)
            elif kind.startswith("tuple[float, ...]"):
                value = tuple(_number(f.name, v) for v in _sequence(f.name, value))
            elif kind.startswith("tuple[str, ...]"):
                value = (value,) if isinstance(value, str) else tuple(str(v) for v in _sequence(f.name, value))
                if not value:
                    raise InvalidParameterError(f"{f.name} must name at least one, got {value!r}")
            else:
                value = _number(f.name, value)
            object.__setattr__(self, f.name, value)
        for w in self.water_types:
            check_water_type(w)
        for c in self.cameras:
            check_camera(c)
        for name, what in (("lamp_share", "a share of the light"), ("noise_shared", "a share of the noise")):
            if getattr(self, name)[1] > 1.0:
                raise InvalidParameterError(f"{name} must be [lo, hi] within [0, 1] ({what}), "
                                            f"got {list(getattr(self, name))}")
        for name in ("lamp_prob", "mild_prob"):
            if getattr(self, name) > 1.0:
                raise InvalidParameterError(f"{name} must be a probability in [0, 1], got {getattr(self, name)!r}")
        if not 0 < self.mild_optical_depth[0]:
            raise InvalidParameterError(f"mild_optical_depth must be 0 < lo <= hi, got {self.mild_optical_depth}")
        if self.optical_depth is not None and not 0 < self.optical_depth[0]:
            raise InvalidParameterError(f"optical_depth must be 0 < lo <= hi, got {self.optical_depth}")


#: Keys drawn with an optional parameter and emitted with it.
_COMPANION_OF = {"medium_seed": "medium_sigma"}


def physics_defaults() -> dict:
    """The base of the Hydra ``physics`` group (``physics/sampler_defaults``, stored by
    ``ruig.conf`` and listed first by ``conf/physics/all.yaml``): every field of
    :class:`SamplerConfig` at its default and ``stages`` at :class:`~ruig.render.Stages`'
    defaults, as plain values. The two dataclasses are the one place these defaults are written."""
    from ruig.render.functional import Stages

    def plain(value):
        return [plain(v) for v in value] if isinstance(value, (tuple, list)) else value

    base = SamplerConfig()
    return {**{f.name: plain(getattr(base, f.name)) for f in fields(SamplerConfig)}, "stages": asdict(Stages())}


def _sequence(name: str, value) -> tuple:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise InvalidParameterError(f"{name} must be a list, got {value!r}")
    return tuple(value)


def _number(name: str, value) -> float:
    """``value`` as a finite float >= 0, or an error naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise InvalidParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _range(name: str, value) -> tuple[float, float]:
    """``(lo, hi)`` floats with 0 <= lo <= hi (one number v: ``(v, v)``), or an error naming ``name``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = (value, value)
    pair = tuple(value) if isinstance(value, (list, tuple)) else ()
    lo, hi = (_number(name, v) for v in pair) if len(pair) == 2 else (None, None)
    if lo is None or lo > hi:
        raise InvalidParameterError(f"{name} must be [lo, hi] with 0 <= lo <= hi (or one number), got {value!r}")
    return lo, hi


@lru_cache(maxsize=None)
def max_depth_for_floor(water: str, camera: str, floor: float) -> float:
    """Largest vertical depth (m, up to 30) where green t_vertical stays >= ``floor``.

    Read off the lookup table (log t_vertical is tabulated per 0.5 m; linear in between).
    """
    lut = get_lut(water, camera)
    log_tv = lut.log_t_vertical[1:, 1].numpy()  # row 0 is d = -step
    depths = np.arange(len(log_tv)) * lut.depth_step_m
    below = np.nonzero(log_tv < math.log(floor))[0]
    if len(below) == 0:
        return float(depths[-1])
    k = below[0]
    if k == 0:
        return 0.0
    f = (math.log(floor) - log_tv[k - 1]) / (log_tv[k] - log_tv[k - 1])
    return float(depths[k - 1] + f * lut.depth_step_m)


@lru_cache(maxsize=None)
def c_at_550(water: str) -> float:
    """Beam attenuation at 550 nm (1/m)."""
    return float(water_spectra(water).c[30])


def generator_for(seed: int, epoch: int, index: int) -> torch.Generator:
    """A torch generator whose stream depends only on (seed, epoch, index)."""
    state = np.random.SeedSequence([int(seed), int(epoch), int(index)]).generate_state(1, np.uint64)[0]
    return torch.Generator().manual_seed(int(state >> np.uint64(1)))


@dataclass
class ParameterSampler:
    """Draws the parameters of one sample; see :class:`SamplerConfig`.

    >>> s = ParameterSampler(SamplerConfig(water_types=("III",)))
    >>> p = s.sample(seed=0, epoch=0, index=7, median_range_m=3.0)
    >>> p["water"], p == s.sample(0, 0, 7, 3.0)
    ('III', True)
    """

    config: SamplerConfig = field(default_factory=SamplerConfig)

    def _uniform(self, gen: torch.Generator, lo: float, hi: float) -> float:
        return float(lo + (hi - lo) * torch.rand((), generator=gen, dtype=torch.float64))

    def _allowed(self, camera: str) -> list[tuple[str, float]]:
        """(water, max depth) pairs that admit at least one depth."""
        lo, hi = self.config.depth_m
        if self.config.discrete_depths_m is not None:  # an explicit list replaces the range
            hi = max(self.config.discrete_depths_m)
        out = []
        for w in self.config.water_types:
            limit = hi if self.config.min_t_vertical is None else min(hi, max_depth_for_floor(w, camera, self.config.min_t_vertical))
            if self.config.discrete_depths_m is not None:
                if any(d <= limit for d in self.config.discrete_depths_m):
                    out.append((w, limit))
            elif limit >= lo:
                out.append((w, limit))
        if not out:
            raise InvalidParameterError(
                f"no water type in {self.config.water_types} reaches depth {lo} m with green vertical "
                f"transmission >= {self.config.min_t_vertical}; lower min_t_vertical or depth_m")
        return out

    def sample(self, seed: int, epoch: int, index: int, median_range_m: float) -> dict:
        cfg = self.config
        gen = generator_for(seed, epoch, index)
        camera = cfg.cameras[int(torch.randint(len(cfg.cameras), (), generator=gen))]
        allowed = self._allowed(camera)
        water, limit = allowed[int(torch.randint(len(allowed), (), generator=gen))]
        if cfg.discrete_depths_m is not None:
            depths = [d for d in cfg.discrete_depths_m if d <= limit]
            depth = float(depths[int(torch.randint(len(depths), (), generator=gen))])
        else:
            depth = self._uniform(gen, cfg.depth_m[0], limit)
        if cfg.optical_depth is None:
            scale = 1.0
        else:
            lo, hi = (math.log(v) for v in cfg.optical_depth)
            tau = math.exp(self._uniform(gen, lo, hi))
            scale = tau / (c_at_550(water) * max(median_range_m, 1e-3))
        gains = torch.exp(cfg.wb_log_sigma * torch.randn(3, generator=gen, dtype=torch.float64))
        draws = {
            "water": water,
            "camera": camera,
            "depth_m": depth,
            "range_scale": scale,
            "k_veil": self._uniform(gen, *cfg.k_veil),
            "exposure_target": self._uniform(gen, *cfg.exposure_target),
            "wb_gains": [float(g) for g in gains / gains.mean()],
            "noise_shot": self._uniform(gen, *cfg.noise_shot),
            "noise_read": self._uniform(gen, *cfg.noise_read),
            "noise_seed": int(torch.randint(2**62, (), generator=gen)),
            "medium_sigma": self._uniform(gen, *cfg.medium_sigma),
            "medium_seed": int(torch.randint(2**62, (), generator=gen)),
            "forward_scatter_px_per_m": self._uniform(gen, *cfg.forward_scatter_px_per_m),
            "seed": int(seed), "epoch": int(epoch), "index": int(index),
        }
        # drawn after every other parameter, so the lamp changes none of them
        share = self._uniform(gen, *cfg.lamp_share)
        draws["lamp_share"] = share if float(torch.rand((), generator=gen, dtype=torch.float64)) < cfg.lamp_prob else 0.0
        draws["noise_shared"] = self._uniform(gen, *cfg.noise_shared)  # last: it moves no other draw
        if cfg.mild_prob > 0 and float(torch.rand((), generator=gen, dtype=torch.float64)) < cfg.mild_prob:
            # drawn after all the others (and only when asked for), so mild_prob=0 draws as before
            lo, hi = cfg.mild_depth_m[0], max(cfg.mild_depth_m[0], min(cfg.mild_depth_m[1], limit))
            draws["depth_m"] = self._uniform(gen, lo, hi)
            if cfg.optical_depth is not None:
                a, b = (math.log(v) for v in cfg.mild_optical_depth)
                draws["range_scale"] = math.exp(self._uniform(gen, a, b)) / (c_at_550(water) * max(median_range_m, 1e-3))
        omitted = cfg.omitted_keys
        return {k: v for k, v in draws.items() if k not in omitted} if omitted else draws
