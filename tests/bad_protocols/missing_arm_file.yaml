name: missing-arm
arm: no_such_arm.yaml   # ERROR-LINE: not found
steps:
  - kind: vent
