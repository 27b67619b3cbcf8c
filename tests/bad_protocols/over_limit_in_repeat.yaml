name: over-limit-in-repeat
limits:
  max_pressure_kpa: {all: 80, s2c3: 50}
steps:
  - kind: repeat
    count: 2
    steps:
      - kind: repeat
        count: 3
        steps:
          - kind: ramp
            target_kpa: {s2c3: 55}   # ERROR-LINE: s2c3
            duration_s: 2
          - kind: vent
