name: slew-default-set-jump
# No limits.max_slew_kpa_s: the rig's default slew limit (100 kPa/s, built-in rig) applies,
# so a jump from 0 to 60 kPa in one sample (6000 kPa/s at 100 Hz) is refused.
steps:
  - kind: set
    kpa:
      s2c1: 60   # ERROR-LINE: default slew limit (100 kPa/s
  - kind: hold
    duration_s: 1
