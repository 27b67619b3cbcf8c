name: limit-above-regulator
limits:
  max_pressure_kpa: 600   # ERROR-LINE: regulator
steps:
  - kind: vent
