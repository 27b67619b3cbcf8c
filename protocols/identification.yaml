# yaml-language-server: $schema=protocol.schema.json
# Pressure-length identification, paper section II.C.1 (Fig. 5): segment 1 (base side,
# "upper") and segment 2 (distal, "lower") actuated separately at 40, 50, 60, 70 and 80 kPa,
# five repetitions per level. One chamber of the segment (c1) is pressurised, so the segment
# bends; the lengths of all three chambers of that segment are measured at the capture mark.
#
# Each of the 2 x 5 x 5 = 50 points: rise to the level in 2 s, wait until the measured
# pressure settles (within 2 kPa for 0.5 s, at most 5 s), capture, hold 1 s for the cameras,
# vent in 2 s, rest 2 s at 0 kPa. At most 50 x 12.01 s = about 10 minutes.
# Every point's segments are tagged {sweep, level_kpa, repetition, segment, chambers, ...}.
#
#   armctl run protocols/identification.yaml --dry-run
#   armctl run protocols/identification.yaml --time-scale 0.01        # fake rig, seconds
name: identification
description: >-
  Paper II.C.1 pressure-length identification: segment 1 and segment 2 separately,
  chamber c1 at 40-80 kPa, five repetitions each.
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 50
metadata:
  paper_section: II.C.1
  figure: "5"
steps:
  - kind: vent
    label: start vented
  - kind: hold
    label: rest before the sweep
    duration_s: 2.0
  - kind: sweep
    name: identification
    segments: [1, 2]            # one segment at a time, segment-major order below
    segment_chambers: [1]       # the chamber pressurised in each segment
    levels_kpa: [40, 50, 60, 70, 80]
    repetitions: 5
    order: [group, level, repetition]   # s1: 40 x5, 50 x5, ...; then s2
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 2.0
    rest_s: 2.0
