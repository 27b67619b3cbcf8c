name: negative-pressure-list
steps:
  - kind: set
    kpa:
      - 0
      - 0
      - -10   # ERROR-LINE: negative
      - 0
      - 0
      - 0
