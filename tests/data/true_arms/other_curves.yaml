# A true arm whose chambers follow other pressure-to-length curves than the built-in arm's
# (armctl/data/default_arm.yaml): segment 1 rises earlier and ends shorter (about linear up to
# 60 kPa, 108 mm at 80 kPa instead of 117.2 mm), segment 2 stays stiffer to 50 kPa and then
# rises steeply to 180 mm. The curves are the real chambers' lengths when pressurised alone
# (their 0 kPa length is the rest length); the passive chambers follow the arm's passive
# curves. Ballooning, marker offset and noise are the built-in true arm's.
#   armctl run protocols/identification.yaml --true-arm tests/data/true_arms/other_curves.yaml
segments:
  - chambers:
      - curve: &s1
          pressure_kpa: [0, 10, 20, 30, 40, 50, 60, 70, 80]
          length_mm: [76.1, 78.4, 80.9, 83.6, 86.5, 89.7, 93.4, 99.0, 108.0]
      - curve: *s1
      - curve: *s1
  - chambers:
      - curve: &s2
          pressure_kpa: [0, 10, 20, 30, 40, 50, 60, 70, 80]
          length_mm: [89.0, 89.9, 91.0, 92.4, 94.3, 97.6, 108.0, 133.0, 180.0]
      - curve: *s2
      - curve: *s2
ballooning:
  gradual_per_kpa: 0.00045
  onset_kpa: 76.0
  width_kpa: 1.5
  steep_gain: 0.155
tracker:
  marker_offset_mm: [0.0, 0.0, 2.4]
  noise_sd_mm: 0.40
  seed: 1
