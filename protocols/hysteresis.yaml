# yaml-language-server: $schema=protocol.schema.json
# Pressure hysteresis: chamber c1 of segment 1, then chamber c1 of segment 2, taken up through
# 20, 40, 60 and 80 kPa and back down through 60, 40 and 20 kPa without venting in between
# (`return: down`), three loops each. The top level is the turning point, captured once.
#
# Each of the 2 x 3 = 6 loops has 7 points: move 20 kPa in 0.4 s (50 kPa/s; the first rise
# from 0 kPa too), settle (2 kPa for 0.5 s, at most 5 s), capture, hold 1 s for the cameras;
# after the last point vent in 2 s and rest 5 s at 0 kPa. At most 6 x (7 x 6.41 + 7) s =
# about 5.2 minutes. Every point is tagged {sweep: hysteresis, level_kpa, direction: up|down,
# repetition, chambers, ...}: the same level reached from below and from above can be compared.
#
#   armctl run protocols/hysteresis.yaml --dry-run
#   armctl run protocols/hysteresis.yaml --time-scale 0.05        # fake rig, seconds
name: hysteresis
description: >-
  Up-and-down loops (20-80 kPa, no venting between levels) on s1c1, then s2c1, three loops
  each: the pressure-shape hysteresis of each segment.
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 50
metadata:
  experiment: hysteresis
steps:
  - kind: vent
    label: start vented
  - kind: hold
    label: rest before the loops
    duration_s: 2.0
  - kind: sweep
    name: hysteresis
    chambers: [s1c1, s2c1]      # one chamber at a time
    levels_kpa: [20, 40, 60, 80]
    return: down                # up through the levels, back down, vent at the end
    repetitions: 3
    order: [group, repetition, level]   # s1c1: loop 1, 2, 3; then s2c1
    rise_s: 0.4                 # every move between levels (20 kPa) takes 0.4 s
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 2.0
    rest_s: 5.0
