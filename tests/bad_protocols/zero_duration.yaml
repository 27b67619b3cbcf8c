name: zero-duration
steps:
  - kind: ramp
    target_kpa: {s1c1: 10}
    duration_s: 0   # ERROR-LINE: greater than 0
