name: negative-duration
steps:
  - kind: vent
  - kind: hold
    duration_s: -1.5   # ERROR-LINE: greater than 0
