name: below-one-sample
rate_hz: 100
steps:
  - kind: hold
    duration_s: 0.001   # ERROR-LINE: shorter than one sample
