name: hold-no-timing
steps:
  - kind: vent
  - kind: hold   # ERROR-LINE: exactly one of duration_s or settle
    label: forever?
