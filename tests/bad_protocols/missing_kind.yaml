name: missing-kind
steps:
  - kind: vent
  - duration_s: 1   # ERROR-LINE: kind
