name: slew-ramp
limits:
  max_slew_kpa_s: 20
steps:
  - kind: ramp
    target_kpa: {s1c1: 10}
    duration_s: 1
  - kind: ramp
    target_kpa: {s1c1: 60}
    duration_s: 1   # ERROR-LINE: max_slew_kpa_s
