# yaml-language-server: $schema=protocol.schema.json
# Workspace sweep (paper Fig. 3, measured instead of simulated): visit a spread of bending
# directions and magnitudes for each segment alone, then for both segments together, and
# capture the tip at every point.
#
# Part 1 -- each segment alone: each single chamber (bend away from it) and each adjacent pair
# (bend away from the pair) at 20, 40, 60 and 80 kPa: 2 segments x 6 directions x 4 levels.
# Part 2 -- both segments: every single chamber of segment 1 with every single chamber of
# segment 2 (9 combinations) at 40, 60 and 80 kPa.
#
# Points rise in 1.6 s, settle, are captured, held 0.5 s, vented in 1 s and rested 0.5 s.
# At most about 75 x 6.6 s = 8.3 minutes.
name: workspace-sweep
description: >-
  Single-segment and two-segment workspace: single chambers and adjacent pairs of each
  segment at 20-80 kPa, then all segment-1 x segment-2 chamber pairs at 40-80 kPa.
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 50
metadata:
  paper_figure: "3"
steps:
  - kind: vent
    label: start vented
  - kind: sweep
    name: single-segment
    chambers:
      - s1c1
      - [s1c1, s1c2]
      - s1c2
      - [s1c2, s1c3]
      - s1c3
      - [s1c3, s1c1]
      - s2c1
      - [s2c1, s2c2]
      - s2c2
      - [s2c2, s2c3]
      - s2c3
      - [s2c3, s2c1]
    levels_kpa: [20, 40, 60, 80]
    repetitions: 1
    rise_s: 1.6
    settle: {tol_kpa: 2.0, settle_s: 0.3, timeout_s: 3.0}
    hold_s: 0.5
    vent_s: 1.0
    rest_s: 0.5
  - kind: sweep
    name: two-segment
    chambers:
      - [s1c1, s2c1]
      - [s1c1, s2c2]
      - [s1c1, s2c3]
      - [s1c2, s2c1]
      - [s1c2, s2c2]
      - [s1c2, s2c3]
      - [s1c3, s2c1]
      - [s1c3, s2c2]
      - [s1c3, s2c3]
    levels_kpa: [40, 60, 80]
    repetitions: 1
    rise_s: 1.6
    settle: {tol_kpa: 2.0, settle_s: 0.3, timeout_s: 3.0}
    hold_s: 0.5
    vent_s: 1.0
    rest_s: 0.5
