name: offset_camera
description: >
  A wrist camera moved on its mount, not turned: 15-20 mm along each optical axis (training +-10 mm), its angles
  within 0.02 rad of the calibration (training +-0.05 rad).
base: full
camera:
  offset_xyz: [0.015, 0.02]
  offset_rpy: [-0.02, 0.02]
