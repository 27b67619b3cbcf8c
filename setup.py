"""Build the optional C parts (all metadata is in pyproject.toml): the renderer of
armctl.log.jsontext and the layout parser of armctl.log.fastjson.

``optional=True``: without a C compiler the install still succeeds and armctl uses its
pure-Python renderer, which writes the same bytes, and its numpy layouts, which read the same
columns (slower: see docs/logs.md).
"""

import os

from setuptools import Extension, setup

FLAGS = ["-O2", "-Wall", "-Wextra", "-Werror=implicit-function-declaration"]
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
