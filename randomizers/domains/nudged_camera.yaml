name: nudged_camera
description: >
  A wrist camera just off its calibration, milder than shifted_camera: 10-14 mm along each axis (training
  +-10 mm) and 0.05-0.065 rad about each (training +-0.05 rad).
base: full
camera:
  offset_xyz: [0.01, 0.014]
  offset_rpy: [0.05, 0.065]
