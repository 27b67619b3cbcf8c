name: unknown-top
rate: 100   # ERROR-LINE: unknown key 'rate'
steps:
  - kind: vent
