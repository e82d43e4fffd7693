"""Build of the compiled kernel; everything else is in pyproject.toml."""

import hashlib
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension
from setuptools import setup

SOURCE = "src/lwr_safety/_dynamics_kernels.cpp"
# The kernel knows the hash of the source it was built from, so that a test
# can tell a stale build (an editable install does not rebuild on an edit).
SOURCE_SHA256 = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes())

setup(
    ext_modules=[
        Pybind11Extension(
            "lwr_safety._dynamics_kernels",
            [SOURCE],
            cxx_std=17,
            extra_compile_args=["-O3"],
            define_macros=[("LWR_SOURCE_SHA256", f'"{SOURCE_SHA256.hexdigest()}"')],
        )
    ]
)
