"""The reference board (firmware/ in a checkout): building it, simulating it, bringing it up.

- :mod:`armctl.board.firmware`: where the firmware lives, ``make``, the simavr harness command.
- :mod:`armctl.board.bringup`: ``armctl board info|test|flash`` as library calls.
"""
