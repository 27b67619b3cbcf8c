name: rate-too-high
rate_hz: 20000   # ERROR-LINE: 10000
steps:
  - kind: vent
