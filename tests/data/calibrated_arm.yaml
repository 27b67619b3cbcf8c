# Test fixture: the output of 'armctl calibrate' on protocols/identification.yaml run on the
# fake rig (--time-scale 0.1), kept as written. A calibrated arm for the IK tests.
# Arm calibrated by 'armctl calibrate' from id.mcap
# (identification data: 150 rows; base arm: id.mcap:arm/default_arm.yaml).
# Fitted segments: 1, 2. Calibration tables:
# mean length per pressure level, made monotone by isotonic regression; geometry
# (chamber offset, angles, dead sections) is the base arm's.
name: paper-two-segment-calibrated
description: Two-segment pneumatic soft arm (Dragon Skin 10 / PDMS), paper section II.B
segments:
- name: s1
  chamber_offset_mm: 12.0
  chamber_angles_deg: [90.0, 210.0, 330.0]
  rest_lengths_mm: [78.5037, 78.5037, 78.5037]
  dead_length_mm: 8.0
  calibration:
    actuated:
      pressure_kpa: [0.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [78.5037, 83.5532, 86.0153, 91.0922, 100.4584, 114.3107]
    passive:
      pressure_kpa: [0.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [78.5037, 78.9015, 79.2057, 79.8371, 80.9218, 84.0313]
- name: s2
  chamber_offset_mm: 12.0
  chamber_angles_deg: [90.0, 210.0, 330.0]
  rest_lengths_mm: [89.0137, 89.0137, 89.0137]
  dead_length_mm: 8.0
  calibration:
    actuated:
      pressure_kpa: [0.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0137, 98.5683, 103.1301, 115.2192, 138.3987, 171.3154]
    passive:
      pressure_kpa: [0.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0137, 90.1191, 90.5704, 92.3496, 96.6366, 107.7214]
