name: slew-sweep-rise
limits:
  max_slew_kpa_s: 30
steps:
  - kind: sweep
    name: too-fast
    chambers: [s1c1]
    levels_kpa: [20, 40]
    rise_s: 1   # ERROR-LINE: max_slew_kpa_s
    hold_s: 1
