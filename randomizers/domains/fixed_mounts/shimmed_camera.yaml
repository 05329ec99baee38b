name: shimmed_camera
description: >
  A single mount: turned +0.04 / +0.02 rad about its optical x / y axes and +0.05 about its view, moved +9 mm along its
  view and +12 / +10 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: 0.04}, {fixed: 0.02}, {fixed: 0.05}]}
  offset_xyz: {per_axis: [{fixed: 0.012}, {fixed: 0.010}, {fixed: 0.009}]}
