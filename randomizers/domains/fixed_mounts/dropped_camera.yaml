name: dropped_camera
description: >
  A single mount: turned -0.03 / -0.06 rad about its optical x / y axes and -0.02 about its view, moved -12 mm along
  its view and +4 / -14 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: -0.03}, {fixed: -0.06}, {fixed: -0.02}]}
  offset_xyz: {per_axis: [{fixed: 0.004}, {fixed: -0.014}, {fixed: -0.012}]}
