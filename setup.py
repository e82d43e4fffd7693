"""Build of the compiled kernel; everything else is in pyproject.toml."""

from pybind11.setup_helpers import Pybind11Extension
from setuptools import setup

setup(
    ext_modules=[
        Pybind11Extension(
            "lwr_safety._dynamics_kernels",
            ["lwr_safety/_dynamics_kernels.cpp"],
            cxx_std=17,
            extra_compile_args=["-O3"],
        )
    ]
)
