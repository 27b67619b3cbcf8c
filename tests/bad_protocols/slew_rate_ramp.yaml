name: slew-rate-ramp
limits:
  max_slew_kpa_s: 20
steps:
  - kind: ramp
    target_kpa: {all: 40}
    rate_kpa_s: 30   # ERROR-LINE: max_slew_kpa_s
