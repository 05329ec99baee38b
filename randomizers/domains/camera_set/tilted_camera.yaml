name: tilted_camera
description: >
  A wrist camera turned on its mount, not moved: 0.07-0.09 rad (4-5 degrees) about each optical axis, negative
  (training +-0.05 rad), its position within 4 mm of the calibration (training +-10 mm).
base: full
camera:
  offset_xyz: [-0.004, 0.004]
  offset_rpy: [-0.09, -0.07]
