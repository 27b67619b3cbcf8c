name: list-wrong-length
steps:
  - kind: set
    kpa: [10, 10, 10, 10, 10]   # ERROR-LINE: expected 6
