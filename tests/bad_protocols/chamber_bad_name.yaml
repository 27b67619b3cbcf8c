name: chamber-bad-name
steps:
  - kind: vent
    chambers:
      - s1c1
      - left   # ERROR-LINE: unknown chamber
