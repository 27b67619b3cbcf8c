name: max-step-jump
limits:
  max_slew_kpa_s: 50
  max_step_kpa: 5
steps:
  - kind: set
    kpa: {s1c1: 4}
  - kind: set
    kpa: {s1c1: 20}   # ERROR-LINE: max_step_kpa
