name: repeat-too-many
steps:
  - kind: repeat
    count: 1000
    steps:
      - kind: repeat
        count: 100000   # ERROR-LINE: more than 100000 schedule segments
        steps:
          - {kind: set, kpa: 1}
          - {kind: vent}
