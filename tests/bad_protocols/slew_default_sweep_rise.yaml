name: slew-default-sweep-rise
# A sweep's rise in one sample (rise_s: 0, the default) under the rig's default slew limit.
steps:
  - kind: sweep
    name: jumps
    chambers: [s1c1]
    levels_kpa:
      - 0.5
      - 30   # ERROR-LINE: slews at 3000 kPa/s
    hold_s: 1
