name: sweep-level-over-limit
steps:
  - kind: sweep
    name: too-high
    segments: [1]
    levels_kpa:
      - 40
      - 80
      - 120   # ERROR-LINE: above limits.max_pressure_kpa
    hold_s: 1
