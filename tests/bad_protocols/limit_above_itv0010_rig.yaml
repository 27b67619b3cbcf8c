name: limit-above-itv0010
rig: support/itv0010_rig.yaml
limits:
  max_pressure_kpa:
    all: 100
    s1c2: 150   # ERROR-LINE: ITV0010
steps:
  - kind: vent
