name: unknown-chamber-segment
steps:
  - kind: ramp
    target_kpa:
      s1c1: 20
      s3c1: 20   # ERROR-LINE: s3c1
    duration_s: 2
