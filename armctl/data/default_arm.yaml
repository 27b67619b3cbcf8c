# Built-in arm: the two-segment pneumatic soft arm of the paper "Design, Fabrication and
# Kinematic Modeling of a 3D-motion Soft Robotic Arm" (section II.B and III.B; docs/rig.md). Units: mm, kPa, degrees. Segment 1 is the base side ("upper"),
# segment 2 the distal one ("lower"). Chambers are segment-major: s1c1, s1c2, s1c3, s2c1, ...
#
# What comes from the paper:
#   * two segments of three chambers, an 8 mm sealed ("dead") section of solid elastomer,
#   * identification at 40..80 kPa; the rise is slow from 10 to 50 kPa and much faster above,
#   * at 80 kPa: segment 1 chamber 117.2 mm (+53.95 %, so rest about 76.1 mm),
#                segment 2 chamber 174.0 mm (+95.51 %, so rest about 89.0 mm).
#
# ASSUMPTIONS (the paper does not give these; replace them with `armctl calibrate` output):
#   * chamber_offset_mm (d, centre line to the chamber's outer-wall centre, paper eq. 7-9):
#     12 mm, a typical value for a moulded three-chamber arm about 30-35 mm across. Not fitted
#     to the paper's Fig. 3 workspace (its scale does not follow from the lengths above).
#   * curve shape between the paper's points: the rest length at 0 kPa, the 80 kPa point, and
#     in between a smooth, strictly increasing, convex rise (about 10 % of the elongation
#     reached by 50 kPa for segment 1, 17 % for segment 2), interpolated by monotone PCHIP.
#   * passive chambers: while one chamber is pressurised, each of the two others elongates by
#     10 % of the pressurised chamber's elongation (the paper measured all three lengths but
#     reports only the pressurised one). Set `passive` from real measurements.
#   * superposition: when several chambers of a segment are pressurised, their elongations add:
#       l_j = rest_j + [A(p_j) - A(0)] + sum over the other chambers k of [P(p_k) - P(0)]
#     (A = actuated curve, P = passive curve). Segments do not influence each other (no load
#     of segment 2 on segment 1, no gravity: paper assumption c).
#   * dead section: the paper's eq. 3-4 put one rigid section after each bending section;
#     dead_length_mm is that section (8 mm, the seal). The seal at the very base is below the
#     base frame, whose origin is where segment 1 starts to bend.
#   * chambers at 90, 210, 330 deg counter-clockwise from +x (chamber 1 on +y), identical
#     rest lengths within a segment, and the calibrated range is exactly the table: 0-80 kPa.
#     Nothing outside a table is ever extrapolated.
name: paper-two-segment
description: Two-segment pneumatic soft arm (Dragon Skin 10 / PDMS), paper section II.B
segments:
  - name: s1
    chamber_offset_mm: 12.0 # assumed (see above)
    chamber_angles_deg: [90.0, 210.0, 330.0]
    rest_lengths_mm: [76.1, 76.1, 76.1] # 117.2 mm / 1.5395
    dead_length_mm: 8.0
    calibration:
      actuated: # the pressurised chamber; 80 kPa -> 117.2 mm from the paper, the rest assumed
        pressure_kpa: [0, 10, 20, 30, 40, 50, 60, 70, 80]
        length_mm: [76.1, 77.1, 78.3, 79.7, 81.5, 84.1, 89.6, 99.6, 117.2]
      passive: # each of the two other chambers (assumed: 10 % of the actuated elongation)
        pressure_kpa: [0, 10, 20, 30, 40, 50, 60, 70, 80]
        length_mm: [76.1, 76.2, 76.32, 76.46, 76.64, 76.9, 77.45, 78.45, 80.21]
  - name: s2
    chamber_offset_mm: 12.0 # assumed (see above)
    chamber_angles_deg: [90.0, 210.0, 330.0]
    rest_lengths_mm: [89.0, 89.0, 89.0] # 174.0 mm / 1.9551
    dead_length_mm: 8.0
    calibration:
      actuated: # 80 kPa -> 174.0 mm from the paper, the rest assumed
        pressure_kpa: [0, 10, 20, 30, 40, 50, 60, 70, 80]
        length_mm: [89.0, 90.8, 92.9, 95.4, 98.6, 103.5, 116.0, 138.5, 174.0]
      passive: # assumed: 10 % of the actuated elongation
        pressure_kpa: [0, 10, 20, 30, 40, 50, 60, 70, 80]
        length_mm: [89.0, 89.18, 89.39, 89.64, 89.96, 90.45, 91.7, 93.95, 97.5]
