"""Build the optional C renderer of armctl.log.jsontext (all metadata is in pyproject.toml).

``optional=True``: without a C compiler the install still succeeds and armctl uses its
pure-Python renderer, which writes the same bytes (slower: see docs/logs.md).
"""

import os

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "armctl.log._jsontext",
            ["armctl/log/_jsontext.c"],
            optional=True,
            libraries=[] if os.name == "nt" else ["m"],
            # -ffp-contract=off: v * 10**d is rounded before the rint trick adds 1.5 * 2**52
            # (a fused multiply-add would round once, unlike numpy in the Python renderer)
            extra_compile_args=[]
            if os.name == "nt"
            else ["-O2", "-Wall", "-Wextra", "-Werror=implicit-function-declaration",
                  "-ffp-contract=off"],
        )
    ]
)
