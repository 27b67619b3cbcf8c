name: infinite-duration
steps:
  - kind: hold
    duration_s: .inf   # ERROR-LINE: finite
