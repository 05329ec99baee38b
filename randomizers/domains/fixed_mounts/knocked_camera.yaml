name: knocked_camera
description: >
  One wrist camera knocked off its calibration, as a real one is: a single mount, not a range. Turned +0.06 / -0.03
  rad about its optical x / y axes (training +-0.05), not about its view, moved +6 mm along its view and -10 / +8 mm
  across it (training +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: 0.06}, {fixed: -0.03}, {fixed: 0.0}]}
  offset_xyz: {per_axis: [{fixed: -0.010}, {fixed: 0.008}, {fixed: 0.006}]}
