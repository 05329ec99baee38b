name: sagged_camera
description: >
  A single mount: turned -0.05 / +0.05 rad about its optical x / y axes and +0.03 about its view, moved -8 mm along its
  view and +6 / +12 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: -0.05}, {fixed: 0.05}, {fixed: 0.03}]}
  offset_xyz: {per_axis: [{fixed: 0.006}, {fixed: 0.012}, {fixed: -0.008}]}
