name: sweep-both
steps:
  - kind: vent
  - kind: sweep   # ERROR-LINE: exactly one of chambers or segments
    name: s
    segments: [1]
    chambers: [s1c1]
    levels_kpa: [40]
