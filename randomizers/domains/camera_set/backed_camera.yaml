name: backed_camera
description: >
  offset_camera's move the other way: 15-20 mm against each optical axis (training +-10 mm; back from the fingers,
  up and to the left), its angles within 0.02 rad of the calibration (training +-0.05 rad).
base: full
camera:
  offset_xyz: [-0.02, -0.015]
  offset_rpy: [-0.02, 0.02]
