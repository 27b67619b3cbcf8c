"""Simulations: everything that stands in for the physical world.

``regulators`` (six ITV0030s), ``board`` and ``emulator`` (the serial board of wire protocol
v1), ``truearm`` (the arm as it really bends, ballooning included) and ``tracker`` (a marker
tracker that measures the true arm). The production path reaches these only through the
registries of backends and trackers.
"""
