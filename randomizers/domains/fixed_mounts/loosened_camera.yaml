name: loosened_camera
description: >
  A single mount: turned -0.07 / -0.02 rad about its optical x / y axes and +0.06 about its view, moved +3 mm along its
  view and +16 / -10 mm across it (training +-0.05 rad, +-10 mm).
base: full
camera:
  offset_rpy: {per_axis: [{fixed: -0.07}, {fixed: -0.02}, {fixed: 0.06}]}
  offset_xyz: {per_axis: [{fixed: 0.016}, {fixed: -0.010}, {fixed: 0.003}]}
