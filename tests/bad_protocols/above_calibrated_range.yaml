# The built-in arm is calibrated up to 80 kPa; the limit (100 kPa) would allow 90.
name: above-calibrated-range
steps:
  - kind: ramp
    target_kpa:
      s1: {c2: 90}   # ERROR-LINE: calibrated range
    duration_s: 3
