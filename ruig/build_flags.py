"""Compiler flags of the C kernels: the one list that ``setup.py`` (at install time) and
:func:`ruig.native.compile_library` (benchmarks and tests) both use. Plain data, no imports:
``setup.py`` reads this file before the package is installed.

-fno-math-errno / -fno-trapping-math let sqrt and the comparisons vectorise; -fno-wrapv undoes
Python's own -fwrapv (signed overflow defined), which kept loops from being optimised (FADE
1.2x slower on flat images); -g0: no debug information in the libraries.
"""

BASE = ("-O3", "-fno-math-errno", "-fno-trapping-math", "-fno-wrapv", "-g0")
#: GCC's tuning for recent Intel CPUs emulates vector gathers; the hardware ones are faster for
#: the render's encode table (measured 0.65 against 2.1 ms per frame). Added where the
#: compiler takes it.
GCC_X86_GATHER = ("-mtune-ctrl=use_gather_2parts,use_gather_4parts,use_gather",)
#: x86-64 levels built beside the default target (ruig.native.x86_level() names the same).
X86_LEVELS = ("x86-64-v3", "x86-64-v4")
#: Per kernel: its source and its own flags. The conventions' Canny and FADE sums are ordered
#: (docs/metrics.md §A): no fused multiply-adds in the metric kernel.
KERNELS = {
    "ruig.render._render_kernel": ("ruig/render/render_kernel.c", ()),
    "ruig.metrics._metric_kernel": ("ruig/metrics/metric_kernel.c", ("-ffp-contract=off",)),
    "ruig.nn._affine_kernel": ("ruig/nn/affine_kernel.c", ()),
}
