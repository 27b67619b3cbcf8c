# Arm identified by 'armctl calibrate' from the markers of a fake-rig run of protocols/identification.yaml
# (191 captures, 852 marker samples, 136 groups; base arm: the built-in, attached to the log).
# Robust least squares on every marker sample; fit RMS 1.106 mm.
# Held at the base arm's values (4): s1.ballooning_step_10kPa, s1.ballooning_step_20kPa, s2.ballooning_step_10kPa, s2.ballooning_step_20kPa.
# chamber_offset_mm and dead_length_mm are the base arm's (markers cannot tell d).
name: paper-two-segment-identified
description: Two-segment pneumatic soft arm (Dragon Skin 10 / PDMS), paper section II.B
segments:
- name: s1
  chamber_offset_mm: 12.0
  chamber_angles_deg: [89.908967, 210.135688, 329.994334]
  rest_lengths_mm: [76.094418, 76.196195, 76.179201]
  dead_length_mm: 8.0
  chamber_calibration:
  - actuated:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [76.1, 77.25979, 78.313993, 79.779213, 81.493268, 84.153906, 89.880314, 99.84806, 116.774287]
    passive:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [76.1, 76.318809, 76.349445, 76.470802, 76.609709, 76.92269, 77.507629, 78.290759, 80.790666]
  - actuated:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [76.1, 77.227271, 78.562751, 79.869355, 81.736867, 84.078549, 89.719817, 99.767227, 116.580261]
    passive:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [76.1, 76.339953, 76.529114, 76.591325, 76.816228, 76.844815, 77.421583, 78.099401, 80.619321]
  - actuated:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [76.1, 77.170478, 78.172053, 79.726062, 81.64902, 84.319619, 89.518737, 99.974631, 116.134473]
    passive:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [76.1, 76.30315, 76.275187, 76.441409, 76.790216, 77.099406, 77.197016, 78.457486, 80.305679]
  ballooning:
    pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 55.0, 60.0, 66.0, 70.0, 75.0, 77.0, 80.0]
    offset_mm: [12.0, 12.0, 12.0, 12.272684, 12.272863, 12.298458, 12.411498, 12.514868, 12.607691, 12.607701,
      12.914741, 13.443506, 13.796525]
  marker_offset_mm: [-0.05701, -0.290219, 2.323516]
- name: s2
  chamber_offset_mm: 12.0
  chamber_angles_deg: [90.053288, 209.870143, 330.041192]
  rest_lengths_mm: [88.075358, 87.709221, 87.824001]
  dead_length_mm: 8.0
  chamber_calibration:
  - actuated:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0, 90.57105, 92.771563, 95.749758, 98.714557, 103.706296, 116.580658, 139.396996,
        173.533982]
    passive:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0, 89.098586, 89.181349, 90.005739, 89.925682, 90.576536, 91.926342, 93.869783, 97.609966]
  - actuated:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0, 91.421063, 92.956637, 95.574194, 98.932872, 103.474012, 116.364999, 139.127218,
        172.936803]
    passive:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0, 89.83176, 89.463979, 89.769745, 90.111878, 90.373703, 91.65795, 93.554692, 96.651495]
  - actuated:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0, 91.085793, 92.947197, 95.213896, 98.204423, 103.668036, 116.007841, 139.36299,
        174.603167]
    passive:
      pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
      length_mm: [89.0, 89.521386, 89.362404, 89.340479, 89.323539, 90.548682, 91.268252, 93.578337, 97.918651]
  ballooning:
    pressure_kpa: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 55.0, 60.0, 66.0, 70.0, 75.0, 77.0, 80.0]
    offset_mm: [12.0, 12.0, 12.0, 12.478399, 12.478936, 12.484161, 12.484307, 12.595232, 12.751829, 12.753439,
      13.266502, 13.836427, 14.266648]
  marker_offset_mm: [0.166198, 0.251041, 3.364302]
