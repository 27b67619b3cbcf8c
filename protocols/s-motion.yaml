# yaml-language-server: $schema=protocol.schema.json
# Kinematic-model location error, paper section II.C.2 (Fig. 6): the arm in an "S" -- the two
# segments bending opposite ways -- at 40, 50, 60, 70 and 80 kPa, five repetitions per level.
#
# A pressurised chamber bends its segment away from itself. Segment 1 gets chamber c1 (at
# 90 deg: the segment bends toward -y); segment 2 gets c2 and c3 together (at 210 and 330 deg:
# their resultant points to -y, so segment 2 bends toward +y). All three are at the level.
#
# Each of the 5 x 5 = 25 points: rise in 2 s, settle (2 kPa for 0.5 s, at most 5 s), capture,
# hold 2 s (the tip is averaged over the still period), vent in 2 s, rest 2 s. At most about
# 5.4 minutes. Points are tagged {sweep: s-motion, level_kpa, repetition, segments, chambers}.
#
#   armctl run protocols/s-motion.yaml --dry-run
name: s-motion
description: >-
  Paper II.C.2 location error: "S" motion (segment 1 and segment 2 bending opposite ways)
  at 40-80 kPa, five repetitions per level.
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 50
metadata:
  paper_section: II.C.2
  figure: "6"
steps:
  - kind: vent
    label: start vented
  - kind: hold
    label: rest before the sweep
    duration_s: 2.0
  - kind: sweep
    name: s-motion
    chambers:
      - [s1c1, s2c2, s2c3]      # one group: pressurised together
    levels_kpa: [40, 50, 60, 70, 80]
    repetitions: 5
    order: [level, repetition, group]
    rise_s: 2.0
    # tol_kpa above the ITV0030's static accuracy (hysteresis plus dead band: up to about
    # 2.3 kPa off the command after a slow ramp), so a settled regulator is never a timeout
    settle: {tol_kpa: 2.5, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 2.0
    vent_s: 2.0
    rest_s: 2.0
