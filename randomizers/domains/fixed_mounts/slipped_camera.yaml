name: slipped_camera
description: >
  A single mount: turned +0.08 / -0.05 rad about its optical x / y axes, not about its view, moved -4 mm along its view
  and -6 / -12 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: 0.08}, {fixed: -0.05}, {fixed: 0.0}]}
  offset_xyz: {per_axis: [{fixed: -0.006}, {fixed: -0.012}, {fixed: -0.004}]}
