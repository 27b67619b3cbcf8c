name: sweep-hold-order
limits: {max_slew_kpa_s: 50}
steps:
  - kind: sweep
    name: stairs
    chambers: [s1c1, s2c1]
    levels_kpa: [20, 40]
    return: hold
    order: [level, group, repetition]   # ERROR-LINE: order must end with level
    rise_s: 1
