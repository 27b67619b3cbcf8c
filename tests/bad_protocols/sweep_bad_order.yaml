name: sweep-bad-order
steps:
  - kind: sweep   # ERROR-LINE: order
    name: s
    segments: [1]
    levels_kpa: [40]
    order: [level, level, group]
