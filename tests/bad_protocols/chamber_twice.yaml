name: chamber-twice
steps:
  - kind: set
    kpa:
      s1c1: 10
      1: 20   # ERROR-LINE: twice
