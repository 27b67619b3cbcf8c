# A true arm whose chambers balloon by a tabulated law that is not the logistic step: the
# effective chamber offset grows slowly to 50 kPa, then along a knee to 13 % at 80 kPa (linear
# between the points, no step at 76 kPa), and part of the elongation goes radial from 60 kPa
# on (length_loss). Marker offset and noise are the built-in true arm's.
#   armctl run protocols/identification.yaml --true-arm tests/data/true_arms/table_ballooning.yaml
ballooning:
  law: table
  table:
    pressure_kpa: [0, 30, 50, 60, 70, 75, 80]
    offset_growth: [0.0, 0.005, 0.015, 0.03, 0.06, 0.09, 0.13]
    length_loss: [0.0, 0.0, 0.0, 0.01, 0.03, 0.05, 0.08]
tracker:
  marker_offset_mm: [0.0, 0.0, 2.4]
  noise_sd_mm: 0.40
  seed: 1
