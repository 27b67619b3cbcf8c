name: negative-pressure
steps:
  - kind: set
    kpa:
      s1c1: 10
      s1c2: -5   # ERROR-LINE: negative
