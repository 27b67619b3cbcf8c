name: segment-list-short
steps:
  - kind: ramp
    target_kpa:
      s1c1: 5
      s2: [10, 20]   # ERROR-LINE: expected 3, got 2
    duration_s: 1
