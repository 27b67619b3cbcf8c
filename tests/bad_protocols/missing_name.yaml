description: no name   # ERROR-LINE: missing required field 'name'
steps:
  - kind: vent
