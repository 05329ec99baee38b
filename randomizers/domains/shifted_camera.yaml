name: shifted_camera
description: >
  A wrist camera mounted off its calibration: 12-20 mm along each axis (training +-10 mm) and 0.06-0.09 rad about
  each (training +-0.05 rad), as after a bracket was knocked or re-fitted.
base: full
camera:
  offset_xyz: [0.012, 0.02]
  offset_rpy: [0.06, 0.09]
