name: settle-timeout
steps:
  - kind: hold
    settle:   # ERROR-LINE: timeout_s
      tol_kpa: 1
      settle_s: 2
      timeout_s: 1
