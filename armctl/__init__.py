"""armctl: run, log, replay and predict experiments on a pneumatic multi-segment soft arm.

The CLI (``armctl``) is a thin layer over this library; everything it does can be imported.
Units at every interface: mm, kPa, s, rad. Log times are int nanoseconds. Chamber order is
segment-major: s1c1, s1c2, s1c3, s2c1, ...
"""

__version__ = "0.1.0"
