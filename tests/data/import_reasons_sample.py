"""A sample for tests/test_import_graph.py: which imports inside functions give a reason."""


def explained():
    import json  # lazy: a reason on the line
    import math

    # lazy: a reason above the block
    import os

    return json, math, os


def unexplained():
    import sys

    return sys
