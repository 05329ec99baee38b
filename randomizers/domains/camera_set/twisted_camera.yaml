name: twisted_camera
description: >
  tilted_camera's turn the other way: 0.07-0.09 rad (4-5 degrees) about each optical axis, positive (training
  +-0.05 rad), its position within 4 mm of the calibration (training +-10 mm).
base: full
camera:
  offset_xyz: [-0.004, 0.004]
  offset_rpy: [0.07, 0.09]
