# A true arm with fabrication asymmetry: in each segment the three chambers elongate by
# different amounts at the same pressure (elongation_scale: a factor on the arm's actuated
# elongation), sit at other angles than 90/210/330 deg (a twisted mould) and at other
# distances from the centre line (chamber offsets d), and their rest lengths differ by a few
# tenths of a millimetre. So chamber 1 and chamber 2 of a segment bend it by different angles,
# in directions that are not 120 deg apart. Ballooning, marker offset and noise are the
# built-in true arm's.
#   armctl run protocols/identification.yaml --true-arm tests/data/true_arms/asymmetric.yaml
segments:
  - chambers:
      - {angle_deg: 95.0, offset_mm: 12.5, elongation_scale: 1.00}
      - {angle_deg: 212.0, offset_mm: 11.6, elongation_scale: 1.15, rest_length_mm: 76.4}
      - {angle_deg: 322.0, offset_mm: 12.2, elongation_scale: 0.88}
  - chambers:
      - {angle_deg: 86.0, offset_mm: 11.8, elongation_scale: 0.92, rest_length_mm: 88.7}
      - {angle_deg: 207.0, offset_mm: 12.4, elongation_scale: 1.00}
      - {angle_deg: 338.0, offset_mm: 12.0, elongation_scale: 1.10}
ballooning:
  gradual_per_kpa: 0.00045
  onset_kpa: 76.0
  width_kpa: 1.5
  steep_gain: 0.155
tracker:
  marker_offset_mm: [0.0, 0.0, 2.4]
  noise_sd_mm: 0.40
  seed: 1
