# The 7th step ramps above the protocol's own limit: the error names that ramp's value.
name: over-limit-step-7
limits:
  max_pressure_kpa: 60
steps:
  - kind: vent
  - kind: ramp
    target_kpa: {s1c1: 30}
    duration_s: 1
  - kind: hold
    duration_s: 1
  - kind: capture
  - kind: ramp
    target_kpa: {s1c1: 0}
    duration_s: 1
  - kind: hold
    duration_s: 0.5
  - kind: ramp
    target_kpa:
      s1c2: 70   # ERROR-LINE: above limits.max_pressure_kpa
    duration_s: 2
  - kind: vent
