name: repeat-float
steps:
  - kind: repeat
    count: 2.5   # ERROR-LINE: valid integer
    steps:
      - kind: hold
        duration_s: 1
