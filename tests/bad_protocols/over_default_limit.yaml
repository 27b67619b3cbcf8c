name: over-default-limit
steps:
  - kind: set
    kpa:
      s2c2: 120   # ERROR-LINE: above limits.max_pressure_kpa
