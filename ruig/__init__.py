"""RUIG: realistic underwater image generation towards restoration.

The package follows the pipeline: :mod:`ruig.optics` (spectral physics, wideband
coefficients, lookup tables) -> :mod:`ruig.render` (tensor renderer) -> :mod:`ruig.data`
(RGB-D sources, parameter sampling, datasets) -> :mod:`ruig.cli` (command-line programs).
"""

__version__ = "0.1.0"
