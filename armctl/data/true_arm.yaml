# The "true" arm: what the fake rig's marker tracker sees (armctl.sim.truearm).
#
# It is deliberately NOT the prediction model. It starts from an arm description (the same
# piecewise-constant-curvature kinematics and pressure->length calibration the model uses) and
# adds the physical effects the model ignores, so that location-error analysis on the fake rig
# has something real to find. Units: mm, kPa.
#
# What is tuned to what (honestly): the paper gives no ballooning law. gradual_per_kpa,
# steep_gain and tracker.marker_offset_mm were fitted by least squares (onset_kpa = 76 and
# width_kpa = 1.5 fixed by hand) so that the noiseless tip error of protocols/s-motion.yaml's
# configuration (s1c1 + s2c2 + s2c3 at the level) on the built-in arm is about
# 2.6, 2.8, 3.6, 5.5 and 39.4 mm at 40, 50, 60, 70 and 80 kPa: the SHAPE of the paper's
# Fig. 6 (below 5.8 mm up to 70 kPa, 39.5 mm at 80 kPa). These numbers are not measured and
# say nothing about the real arm's material; they give the analysis something to find.
# The marker noise is set from Table I of the paper (stereo error mean 0.64 mm, SD 0.25 mm).
# Gravity sag is off by default (the paper ignores gravity).

# Arm description the true arm is built on; null = the built-in default arm. A relative path is
# resolved against this file's folder.
arm: null

# Optional: how the real chambers differ from that arm (the true arm's own physics, not the
# model's): one entry per segment, base first, each with its three chambers c1 c2 c3, every
# field optional (tests/data/true_arms/ has examples):
#   segments:
#     - chambers:
#         - angle_deg: 95.0          # around the axis, ccw from +x (default: the arm's)
#           offset_mm: 12.5          # d, centre line to the chamber (default: the arm's)
#           elongation_scale: 1.1    # factor on its own elongation curve(p) - curve(0)
#           rest_length_mm: 76.4     # its 0 kPa length (default: the arm's)
#         - curve:                   # its length against its own pressure, alone
#             pressure_kpa: [0, 40, 80]          # from 0 kPa, strictly increasing, covering
#             length_mm: [76.1, 84.0, 110.0]     # the arm's range; PCHIP between the points
#         - {}
# l_j = rest_j + scale_j [curve_j(p_j) - curve_j(0)] + the arm's passive elongation from the
# other chambers; the segment's arc follows from the chambers' own angles and offsets through
# l_j = L - d_j (u_x cos a_j + u_y sin a_j). Absent (as here): the arm's chambers exactly.

# Radial ballooning of pressurised chambers. For a segment whose highest chamber pressure is p:
#   s(p) = 1 / (1 + exp(-(p - onset_kpa) / width_kpa))           the steep rise, 0..1
#   g(p) = gradual_per_kpa * p + steep_gain * s(p)
#   effective chamber offset  d_eff = d * (1 + g(p))   (a ballooned chamber pushes less far from
#       the axis than its length says: the segment bends less than the model predicts)
#   mean elongation of the segment shrinks by the factor (1 - length_loss * s(p))  (part of
#       the chamber's expansion goes radial instead of axial)
# This is `law: logistic` (the default). `law: table` takes g(p) and the lost fraction of the
# elongation from a monotone table instead, linear between its points and constant after the
# last (the logistic parameters are then left out):
#   ballooning:
#     law: table
#     table:
#       pressure_kpa: [0, 50, 70, 80]        # from 0 kPa, strictly increasing
#       offset_growth: [0, 0.01, 0.05, 0.12] # g(p) >= 0, non-decreasing
#       length_loss: [0, 0, 0.02, 0.06]      # optional, 0 <= loss < 1, non-decreasing
ballooning:
  gradual_per_kpa: 0.00045
  onset_kpa: 76.0
  width_kpa: 1.5
  steep_gain: 0.155
  length_loss: 0.0

# Optional gravity sag: each marker moves along `direction` (unit vector in the base frame) by
# per_mm2 * r^2, r = the marker's distance from the base axis across `direction`. 0 = off.
gravity_sag:
  per_mm2: 0.0
  direction: [0.0, 0.0, -1.0]

# The simulated marker tracker (armctl run --tracker fake).
tracker:
  rate_hz: 50.0
  # where each marker sits in its segment-end frame (mm): a marker bead on the end cap, 2.4 mm
  # beyond the backbone's end along the tip axis. Tuned (with the ballooning) so the
  # low-pressure error is a few mm like the paper's (it is a constant offset the model cannot
  # know about).
  marker_offset_mm: [0.0, 0.0, 2.4]
  # optional, per marker: its own offset instead, e.g. {s1_end: [3, 0, 4], tip: [0, -3, 4]}
  marker_offsets_mm: {}
  # isotropic Gaussian noise per axis; the 3-D error norm then has mean 1.596 * sigma
  # (0.64 mm for sigma 0.40, Table I: 0.6381 mm) and SD 0.673 * sigma (0.27 mm; Table I: 0.25 mm)
  noise_sd_mm: 0.40
  seed: 1
