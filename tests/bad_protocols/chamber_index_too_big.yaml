name: chamber-index
steps:
  - kind: set
    kpa:
      7: 10   # ERROR-LINE: chamber 7
