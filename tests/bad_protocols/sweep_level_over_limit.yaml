name: sweep-level-over-limit
steps:
  - kind: sweep
    name: too-high
    segments: [1]
    levels_kpa:
      - 40
      - 80
      - 120   # ERROR-LINE: above limits.max_pressure_kpa
    rise_s: 2   # 60 kPa/s at most: inside the rig's default slew limit
    hold_s: 1
