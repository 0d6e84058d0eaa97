"""Tables and figures of wideband coefficients (used by ``ruig-optics``)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.io import atomic_output
from ruig.optics.spectra import COASTAL_TYPES, OCEAN_TYPES, WATER_TYPES, check_water_type
from ruig.optics.wideband import beta_d, check_nonnegative, spectral_model, wideband

_GROUPS = {"all": WATER_TYPES, "ocean": OCEAN_TYPES, "coastal": COASTAL_TYPES}
FIELDS = ("t_vertical", "beta_d", "beta_b", "b_inf")


def parse_water_types(value) -> tuple[str, ...]:
    """``all``/``ocean``/``coastal``, one type name, or a sequence of names -> tuple of names.

    >>> parse_water_types("coastal")
    ('1C', '3C', '5C', '7C', '9C')
    >>> parse_water_types(["I", "9C"])
    ('I', '9C')
    """
    if isinstance(value, str):
        if value in _GROUPS:
            return _GROUPS[value]
        return (check_water_type(value),)
    if isinstance(value, (int, float, bool)) or value is None or not hasattr(value, "__iter__"):
        return (check_water_type(str(value)),)  # a lone number or null: an unknown name, said so
    names = tuple(str(v) for v in value)
    if not names:
        raise UnknownNameError("water type", "[]", (*_GROUPS, *WATER_TYPES))
    return tuple(check_water_type(n) for n in names)


def _number(name: str, value) -> float:
    try:
        return float(check_nonnegative(name, float(value)))
    except (TypeError, ValueError) as err:
        if isinstance(err, InvalidParameterError):
            raise
        raise InvalidParameterError(f"{name} must be a number in metres, got {value!r}") from None


def wideband_table(waters: Sequence[str], depth_m, range_m, camera: str = "nikon_d90",
                   kd_source: str = "jerlov1976") -> list[dict]:
    """One row per water type: water, camera, depth_m, range_m and the 12 coefficients."""
    d, r = _number("depth_m", depth_m), _number("range_m", range_m)
    rows = []
    for w in waters:
        wb = wideband(w, d, r, camera=camera, kd_source=kd_source)
        row = {"water": w, "camera": camera, "depth_m": d, "range_m": r}
        for f in FIELDS:
            for ch, v in zip("RGB", getattr(wb, f)):
                row[f"{f}_{ch}"] = v
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """Fixed-width text table (R/G/B per quantity)."""
    head = f"camera {rows[0]['camera']}, vertical depth {rows[0]['depth_m']:g} m, range {rows[0]['range_m']:g} m"
    cols = "  ".join(f"{f:>20s}" for f in FIELDS)
    lines = [head, f"{'water':>5s}  {cols}", f"{'':>5s}  " + "  ".join(f"{'R / G / B':>20s}" for _ in FIELDS)]
    for row in rows:
        cells = ["/".join(f"{row[f'{f}_{c}']:.3f}" for c in "RGB") for f in FIELDS]
        lines.append(f"{row['water']:>5s}  " + "  ".join(f"{c:>20s}" for c in cells))
    return "\n".join(lines)


def write_csv(rows: list[dict], path: Path) -> Path:
    """Write ``rows`` as CSV atomically (temporary name, then rename)."""
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def plot_figure3(path: Path, depth_m: float = 5.0, range_m: float = 5.0, camera: str = "nikon_d90",
                 kd_source: str = "jerlov1976", range_types: Sequence[str] = ("I", "IB", "III", "3C", "9C")) -> Path:
    """The paper's Figure 3 (beta_d per channel for the 10 types, ocean vs coastal) plus
    beta_d against range for a few types, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d, r = _number("depth_m", depth_m), _number("range_m", range_m)
    colours = ("tab:red", "tab:green", "tab:blue")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for ax, (title, group) in zip(axes[:2], (("Oceanic", OCEAN_TYPES), ("Coastal", COASTAL_TYPES))):
        values = np.array([wideband(w, d, r, camera, kd_source).beta_d for w in group])
        x = np.arange(len(group))
        for ch in range(3):
            ax.bar(x + (ch - 1) * 0.27, values[:, ch], width=0.27, color=colours[ch], label="RGB"[ch])
        ax.set_xticks(x, group)
        ax.set_title(f"{title}: $\\beta_D$ at d = {d:g} m, r = {r:g} m")
        ax.set_ylabel(r"$\beta_D$ (1/m)")
        ax.legend()
    ranges = np.linspace(0.0, 20.0, 201)
    styles = ("-", "--", ":", "-.", (0, (1, 3)))
    ax = axes[2]
    for style, w in zip(styles, range_types):
        coeff = beta_d(spectral_model(w, camera, kd_source), np.full_like(ranges, d), ranges)
        for ch in range(3):
            ax.plot(ranges, coeff[:, ch], color=colours[ch], linestyle=style, label=w if ch == 0 else None)
    ax.set_yscale("log")
    ax.set_xlabel("range r (m)")
    ax.set_ylabel(r"$\beta_D$ (1/m)")
    ax.set_title(f"$\\beta_D$ against range (d = {d:g} m; colour = channel)")
    ax.legend(title="water type")
    fig.suptitle(f"Wideband direct-signal attenuation, camera {camera}")
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
