name: repeat-empty
steps:
  - kind: repeat
    count: 2
    steps: []   # ERROR-LINE: at least 1
