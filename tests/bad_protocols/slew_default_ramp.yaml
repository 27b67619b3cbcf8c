name: slew-default-ramp
# No limits.max_slew_kpa_s: a ramp of 40 kPa in 0.2 s (200 kPa/s) breaks the rig's default.
steps:
  - kind: ramp
    target_kpa: {s1c2: 40}
    duration_s: 1
  - kind: ramp
    target_kpa: {s1c2: 80}
    duration_s: 0.2   # ERROR-LINE: default_max_slew_kpa_s
