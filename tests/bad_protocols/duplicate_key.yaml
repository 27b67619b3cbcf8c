name: dup
rate_hz: 100
steps:
  - kind: hold
    duration_s: 1
    duration_s: 2   # ERROR-LINE: duplicate
