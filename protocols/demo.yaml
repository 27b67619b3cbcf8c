# yaml-language-server: $schema=protocol.schema.json
# A short tour of the arm (at most 9.1 s): bend segment 1, bend segment 2 the other way,
# combine them into an "S", breathe all six chambers twice, vent.
# Dry run:  armctl run protocols/demo.yaml --dry-run
name: demo
description: Bend each segment, make an S, pulse all chambers, vent. Under 15 s.
rate_hz: 100
limits:
  max_pressure_kpa: 100      # interlock on measured pressure, every chamber
  max_slew_kpa_s: 100        # no command changes faster than this (venting excepted)
  max_step_kpa: 5            # a `set` may jump at most this much in one sample
steps:
  - kind: ramp
    label: bend segment 1
    target_kpa: {s1c1: 50}
    duration_s: 1.0
  - kind: hold
    settle: {tol_kpa: 3, settle_s: 0.2, timeout_s: 1.0}
  - kind: capture
    label: segment 1 bent
  - kind: ramp
    label: bend segment 2 the other way
    target_kpa: {s1c1: 0, s2c2: 50, s2c3: 50}
    duration_s: 1.0
  - kind: hold
    settle: {tol_kpa: 3, settle_s: 0.2, timeout_s: 1.0}
  - kind: capture
    label: segment 2 bent
  - kind: ramp
    label: S shape
    target_kpa: {s1c1: 50}
    rate_kpa_s: 50
  - kind: hold
    duration_s: 0.5
  - kind: capture
    label: S shape
    tags: {shape: S}
  - kind: vent
    duration_s: 0.5
  - kind: repeat
    count: 2
    steps:
      - kind: ramp
        target_kpa: {all: 30}
        duration_s: 0.6
      - kind: set
        kpa: {all: 32}
      - kind: hold
        duration_s: 0.3
      - kind: capture
        label: all chambers at 32 kPa
      - kind: ramp
        target_kpa: 0
        duration_s: 0.6
  - kind: vent
