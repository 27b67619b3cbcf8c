name: unclosed
steps:
  - kind: set
    kpa: {s1c1: 40
  - kind: vent   # ERROR-LINE: syntax
