# A true arm hanging from its base (gravity along +z of the base frame, down the arm) that
# sags under its own weight: each marker moves along gravity by per_mm2 * r^2, r its lateral
# distance from the vertical through the base (0.0005 mm/mm^2: 1.8 mm at r = 60 mm, 5 mm at
# r = 100 mm). Ballooning, marker offset and noise are the built-in true arm's.
#   armctl run protocols/identification.yaml --true-arm tests/data/true_arms/gravity.yaml
ballooning:
  gradual_per_kpa: 0.00045
  onset_kpa: 76.0
  width_kpa: 1.5
  steep_gain: 0.155
gravity_sag:
  per_mm2: 0.0005
  direction: [0.0, 0.0, 1.0]
tracker:
  marker_offset_mm: [0.0, 0.0, 2.4]
  noise_sd_mm: 0.40
  seed: 1
