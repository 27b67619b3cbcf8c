name: unknown-step-key
steps:
  - kind: hold
    duraton_s: 1   # ERROR-LINE: unknown key 'duraton_s'
