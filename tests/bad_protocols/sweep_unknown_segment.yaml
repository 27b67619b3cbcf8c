name: sweep-unknown-segment
steps:
  - kind: sweep
    name: s
    segments:
      - 1
      - 3   # ERROR-LINE: segment 3
    levels_kpa: [40]
    hold_s: 1
