- kind: set   # ERROR-LINE: mapping
  kpa: 10
