# yaml-language-server: $schema=protocol.schema.json
# Identification of the whole arm from its markers (docs/analysis.md, "The identification
# protocol: why each pose"): 200 capture poses, single chambers, pairs (even and
# uneven), whole segments, both segments together and mixed levels, 0-80 kPa. Every pose
# is captured after the measured pressure settles (within 2 kPa for 0.5 s, at most 5 s),
# with the arm still for 0.5-1 s.
#
#   1. identification (50): the paper's II.C.1 design (Fig. 5): c1 of segment 1, then of
#      segment 2, at 40-80 kPa, five repetitions each, vented between points. The repetitions
#      measure the marker noise and the arm's repeatability.
#   2. rest (3 + 3): the vented arm at the start and at the end (rest lengths, marker offsets).
#   3. single-chamber (72): each of the six chambers alone, a staircase up through
#      10-80 kPa, dense from 60 kPa where ballooning sets in (60, 66, 70, 74, 76, 78, 80).
#   4. pairs (24): two chambers of one segment together, 30-80 kPa.
#   5. whole-segment (6): all three chambers of a segment at once (elongation, no bend).
#   6. two-segment (19): chambers of both segments together, bending the same way (C) or
#      opposite ways (S, as in protocols/s-motion.yaml), 40-80 kPa.
#   7. mixed (10): chambers of both segments at different levels (once: a second pass of
#      the same ten maps added least, so it became the 76-78 kPa captures of 3. and 8.).
#   8. uneven pairs (13): two chambers of a segment at unequal levels (d(p) across levels).
#
# At most about 29 minutes (every settle to its timeout), at least about 15.
#   armctl run protocols/identification.yaml --dry-run
#   armctl run protocols/identification.yaml --time-scale 0.01        # fake rig, seconds
name: identification
description: >-
  Marker-based identification of the whole arm: the paper's II.C.1 points (c1, 40-80 kPa,
  five repetitions), rest poses, every chamber alone on a staircase dense at high pressure,
  pairs (even and uneven), whole segments, both segments together and mixed levels: 200
  captures, 0-80 kPa.
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 50
metadata:
  paper_section: II.C.1
  figure: "5"
  captures: 200
steps:
  - kind: vent
    label: start vented
  - kind: repeat
    count: 3
    steps:
      - kind: hold
        label: rest
        duration_s: 1.0
      - kind: capture
        label: rest at the start
        tags: {pose: rest}
        duration_s: 0.5
  # 1. the paper's design: repetitions for the noise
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
  # 3. every chamber alone: per-chamber curves, angles and offsets; dense where it balloons
  - kind: sweep
    name: single-chamber
    chambers: [s1c1, s1c2, s1c3, s2c1, s2c2, s2c3]
    levels_kpa: [10, 20, 30, 40, 50, 60, 66, 70, 74, 76, 78, 80]
    return: hold                # a staircase up, vented after 80 kPa: always from below
    rise_s: 0.5                 # 10 kPa steps at 20 kPa/s (the first 10 kPa too)
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 0.5
    vent_s: 2.0
    rest_s: 2.0
  # 4. two chambers of a segment: superposition, the passive chambers, a bent ballooned pair
  - kind: sweep
    name: pairs
    chambers:
      - [s1c1, s1c2]
      - [s1c2, s1c3]
      - [s1c1, s1c3]
      - [s2c1, s2c2]
      - [s2c2, s2c3]
      - [s2c1, s2c3]
    levels_kpa: [30, 60, 75, 80]
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 0.5
    vent_s: 1.5
    rest_s: 1.5
  # 5. a whole segment: the mean elongation and its loss to ballooning, without a bend
  - kind: sweep
    name: whole-segment
    levels_kpa:
      s1: [40, 70, 80]
      s2: [40, 70, 80]
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 0.5
    vent_s: 1.5
    rest_s: 1.5
  # 6. both segments together: segment 1 carries segment 2 bent (C and S shapes)
  - kind: sweep
    name: two-segment
    levels_kpa:
      s1c1+s2c1: [40, 60, 70, 80]          # C: both bend the same way
      s1c1+s2c2+s2c3: [40, 55, 70, 80]     # S: the S-motion's pose
      s1c2+s2c3: [40, 60, 75, 80]
      s1c3+s2c2: [40, 60, 75, 80]
      s1c2+s1c3+s2c1: [50, 70, 80]         # S the other way
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 0.5
    vent_s: 1.5
    rest_s: 1.5
  # 7. mixed levels on both segments (each segment balloons at its own pressure), once
  - kind: repeat
    count: 1
    steps:
      - {kind: ramp, target_kpa: {s1c1: 70, s1c2: 30, s2c3: 50}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 1, tags: {pose: mixed, mixed: 1}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c2: 80, s2c1: 40, s2c2: 65}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 2, tags: {pose: mixed, mixed: 2}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c1: 20, s1c3: 60, s2c2: 80}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 3, tags: {pose: mixed, mixed: 3}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c1: 45, s2c1: 75, s2c3: 25}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 4, tags: {pose: mixed, mixed: 4}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c2: 65, s1c3: 35, s2c2: 35, s2c3: 70}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 5, tags: {pose: mixed, mixed: 5}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c1: 80, s1c3: 50, s2c1: 60, s2c2: 20}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 6, tags: {pose: mixed, mixed: 6}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c3: 75, s2c1: 80, s2c3: 45}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 7, tags: {pose: mixed, mixed: 7}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c1: 30, s1c2: 55, s2c2: 55, s2c3: 78}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 8, tags: {pose: mixed, mixed: 8}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - {kind: ramp, target_kpa: {s1c2: 40, s2c1: 20, s2c2: 72, s2c3: 68}, duration_s: 2.0}
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 9, tags: {pose: mixed, mixed: 9}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
      - kind: ramp
        target_kpa: {s1c1: 60, s1c2: 62, s1c3: 25, s2c1: 50, s2c3: 80}
        duration_s: 2.0
      - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
      - {kind: capture, label: mixed 10, tags: {pose: mixed, mixed: 10}, duration_s: 0.5}
      - {kind: vent, duration_s: 1.5}
      - {kind: hold, duration_s: 1.5}
  # 8. two chambers of one segment at unequal levels: the lower one bends the segment
  #    as much as its chamber's elongation over d(p) at the HIGHER pressure, which ties
  #    d(p) at one level to d(p) at another (equal levels cannot: a common scale of a
  #    level's elongation differences and of d(p) there moves no marker)
  - {kind: ramp, target_kpa: {s1c1: 80, s1c2: 40}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 1, tags: {pose: uneven-pair, uneven: 1}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s1c2: 80, s1c3: 60}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 2, tags: {pose: uneven-pair, uneven: 2}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s1c3: 80, s1c1: 70}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 3, tags: {pose: uneven-pair, uneven: 3}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s1c1: 77, s1c3: 50}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 4, tags: {pose: uneven-pair, uneven: 4}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c1: 80, s2c2: 40}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 5, tags: {pose: uneven-pair, uneven: 5}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c2: 80, s2c3: 60}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 6, tags: {pose: uneven-pair, uneven: 6}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c3: 80, s2c1: 70}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 7, tags: {pose: uneven-pair, uneven: 7}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c1: 77, s2c3: 50}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 8, tags: {pose: uneven-pair, uneven: 8}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c2: 74, s2c1: 30}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 9, tags: {pose: uneven-pair, uneven: 9}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s1c2: 78, s1c1: 45}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 10, tags: {pose: uneven-pair, uneven: 10}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s1c3: 78, s1c2: 35}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 11, tags: {pose: uneven-pair, uneven: 11}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c2: 78, s2c3: 45}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 12, tags: {pose: uneven-pair, uneven: 12}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  - {kind: ramp, target_kpa: {s2c3: 78, s2c2: 35}, duration_s: 2.0}
  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}
  - {kind: capture, label: uneven pair 13, tags: {pose: uneven-pair, uneven: 13}, duration_s: 0.5}
  - {kind: vent, duration_s: 1.5}
  - {kind: hold, duration_s: 1.5}
  # 2. the vented arm again at the end (has anything crept?)
  - kind: repeat
    count: 3
    steps:
      - kind: hold
        label: rest
        duration_s: 1.0
      - kind: capture
        label: rest at the end
        tags: {pose: rest}
        duration_s: 0.5
