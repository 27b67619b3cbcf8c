# A true arm whose markers sit 5 mm from the segments' ends, not on the axis: the segment-1
# marker 3 mm to the side (+x of its end frame) and 4 mm beyond the end, the tip marker 3 mm
# to -y and 4 mm beyond (both 5 mm from the end point). A model that ignores marker offsets
# is off by up to 5 mm at every pose. Ballooning and noise are the built-in true arm's.
#   armctl run protocols/identification.yaml --true-arm tests/data/true_arms/offsets_5mm.yaml
ballooning:
  gradual_per_kpa: 0.00045
  onset_kpa: 76.0
  width_kpa: 1.5
  steep_gain: 0.155
tracker:
  marker_offsets_mm:
    s1_end: [3.0, 0.0, 4.0]
    tip: [0.0, -3.0, 4.0]
  noise_sd_mm: 0.40
  seed: 1
