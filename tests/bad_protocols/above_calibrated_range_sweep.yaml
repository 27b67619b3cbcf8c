name: above-calibrated-range-sweep
limits:
  max_pressure_kpa: 120
steps:
  - kind: sweep
    name: high
    chambers: [[s1c1, s2c2]]
    levels_kpa: [60, 70, 80,
      85]   # ERROR-LINE: calibrated range
    rise_s: 2
