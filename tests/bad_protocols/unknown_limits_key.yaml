name: unknown-limits-key
limits:
  max_pressure_kpa: 90
  max_slew: 20   # ERROR-LINE: unknown key 'max_slew'
steps:
  - kind: vent
