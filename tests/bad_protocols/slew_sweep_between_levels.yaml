name: slew-sweep-between-levels
# A staircase: the first rise (0 -> 10 kPa in 0.5 s, 20 kPa/s) is slow enough, the move from
# 10 to 40 kPa in the same 0.5 s (60 kPa/s) is not.
limits: {max_slew_kpa_s: 50}
steps:
  - kind: sweep
    name: stairs
    chambers: [s2c2]
    levels_kpa: [10, 40]
    return: hold
    rise_s: 0.5   # ERROR-LINE: slews at 60 kPa/s
