name: wrong-type-duration
steps:
  - kind: hold
    duration_s: "2 s"   # ERROR-LINE: valid number
