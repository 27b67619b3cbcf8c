name: unknown-kind
steps:
  - kind: vent
  - kind: wait   # ERROR-LINE: wait
    duration_s: 1
