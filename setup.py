"""The compiled parts of granxr: the C dump row parser and the C pair search kernels
(everything else is in pyproject.toml).

``optional=True``: without a C compiler the install still works, the dump rows are parsed by
the plain Python/NumPy parser (granxr.io.dump.text) and pairs are searched by the numpy kernel
(granxr.analysis._cells). No -march=native (the wheel or the editable build may run on another
CPU), no -ffast-math (the number conversions are exact) and -ffp-contract=off (no fused
multiply-adds: the results are the same bits on CPUs with and without FMA).
"""

from setuptools import Extension, setup

FLAGS = ["-O3", "-std=c99", "-ffp-contract=off"]

setup(
    ext_modules=[
        Extension(
            "granxr.io.dump._rows",
            sources=["granxr/io/dump/_rows.c"],
            extra_compile_args=FLAGS,
            optional=True,
        ),
        Extension(
            "granxr.analysis._pairs",
            sources=["granxr/analysis/_pairs.c"],
            extra_compile_args=FLAGS,
            optional=True,
        ),
    ]
)
