name: wrong-type-rate
rate_hz: fast   # ERROR-LINE: valid number
steps:
  - kind: vent
