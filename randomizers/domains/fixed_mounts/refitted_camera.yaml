name: refitted_camera
description: >
  A single mount, as after the bracket was refitted: turned +0.02 / +0.07 rad about its optical x / y axes and -0.04
  about its view, moved +14 mm along its view and -14 / -6 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: 0.02}, {fixed: 0.07}, {fixed: -0.04}]}
  offset_xyz: {per_axis: [{fixed: -0.014}, {fixed: -0.006}, {fixed: 0.014}]}
