name: pressure-nan
steps:
  - kind: set
    kpa:
      all: .nan   # ERROR-LINE: finite
