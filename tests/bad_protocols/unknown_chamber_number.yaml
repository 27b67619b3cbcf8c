name: unknown-chamber-number
steps:
  - kind: set
    kpa:
      s1c4: 10   # ERROR-LINE: s1c4
