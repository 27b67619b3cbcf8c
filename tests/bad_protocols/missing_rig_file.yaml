name: missing-rig
rig: rigs/nowhere.yaml   # ERROR-LINE: not found
steps:
  - kind: vent
