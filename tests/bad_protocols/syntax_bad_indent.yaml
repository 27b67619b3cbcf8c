name: bad-indent
steps:
  - kind: hold
    duration_s: 1
   label: misaligned   # ERROR-LINE: syntax
