name: repeat-zero
steps:
  - kind: repeat
    count: 0   # ERROR-LINE: greater than or equal to 1
    steps:
      - kind: hold
        duration_s: 1
