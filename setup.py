"""Build the optional C parts (all metadata is in pyproject.toml): the renderer of
armctl.log.jsontext and the layout parser of armctl.log.fastjson.

``optional=True``: without a C compiler the install still succeeds and armctl uses its
pure-Python renderer, which writes the same bytes, and its numpy layouts, which read the same
columns (slower: see docs/logs.md).
"""

import os

from setuptools import Extension, setup

# -ffp-contract=off: the renderer rounds v * 10**d before its rint trick adds 1.5 * 2**52 (a
# fused multiply-add would round once, unlike numpy in the Python renderer); MSVC (Windows)
# takes its defaults, which do not contract
FLAGS = (
    []
    if os.name == "nt"
    else ["-O2", "-Wall", "-Wextra", "-Werror=implicit-function-declaration", "-ffp-contract=off"]
)
LIBS = [] if os.name == "nt" else ["m"]

setup(
    ext_modules=[
        Extension(
            "armctl.log._jsontext",
            ["armctl/log/_jsontext.c"],
            optional=True,
            libraries=LIBS,
            extra_compile_args=FLAGS,
        ),
        Extension(
            "armctl.log._fastjson",
            ["armctl/log/_fastjson.c"],
            optional=True,
            libraries=LIBS,
            extra_compile_args=FLAGS,
        ),
    ]
)
