name: pressure-bool
steps:
  - kind: set
    kpa: {s1c1: yes}   # ERROR-LINE: boolean
