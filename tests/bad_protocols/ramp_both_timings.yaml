name: ramp-both
steps:
  - kind: ramp   # ERROR-LINE: exactly one of duration_s or rate_kpa_s
    target_kpa: 10
    duration_s: 1
    rate_kpa_s: 10
