name: swapped_camera
description: >
  A single mount, as after a camera was swapped for another: turned -0.02 / +0.08 rad about its optical x / y axes and
  -0.06 about its view, moved +16 mm along its view and +10 / -4 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: -0.02}, {fixed: 0.08}, {fixed: -0.06}]}
  offset_xyz: {per_axis: [{fixed: 0.010}, {fixed: -0.004}, {fixed: 0.016}]}
