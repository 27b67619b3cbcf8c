name: sweep-levels-unknown-chamber
limits: {max_slew_kpa_s: 50}
steps:
  - kind: sweep
    name: own-levels
    levels_kpa:
      s1c1: [20, 40]
      s2c4+s2c1: [10, 30]   # ERROR-LINE: unknown chamber 's2c4'
    rise_s: 1
