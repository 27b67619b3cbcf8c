name: pressure-string
steps:
  - kind: ramp
    target_kpa:
      s2c1: 40kPa   # ERROR-LINE: number
    duration_s: 2
