"""The one compiled part of granxr: the C dump row parser (everything else is in pyproject.toml).

``optional=True``: without a C compiler the install still works, and the dump rows are parsed
by the plain Python/NumPy parser (granxr.io.dump.text). No -march=native (the wheel or the
editable build may run on another CPU) and no -ffast-math (the number conversions are exact).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "granxr.io.dump._rows",
            sources=["granxr/io/dump/_rows.c"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        )
    ]
)
