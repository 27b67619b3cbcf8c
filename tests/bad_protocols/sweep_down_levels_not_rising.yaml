name: sweep-down-levels-not-rising
limits: {max_slew_kpa_s: 50}
steps:
  - kind: sweep
    name: loop
    chambers: [s1c1]
    return: down          # up through the levels and back: they must rise
    levels_kpa:
      - 20
      - 60
      - 40   # ERROR-LINE: must rise
    rise_s: 1
