name: slew-set-jump
limits:
  max_slew_kpa_s: 50
steps:
  - kind: set
    kpa:
      s1c3: 40   # ERROR-LINE: jump
