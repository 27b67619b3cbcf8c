# A rig of six ITV0010 regulators (0-100 kPa), used by limit_above_itv0010_rig.yaml.
name: six-itv0010
defaults:
  part: ITV0010-2BL
channels:
  - {name: s1c1}
  - {name: s1c2}
  - {name: s1c3}
  - {name: s2c1}
  - {name: s2c2}
  - {name: s2c3}
