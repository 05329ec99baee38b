name: mirrored_camera
description: >
  nudged_camera's miscalibration with every sign turned: 10-14 mm against each optical axis (training +-10 mm) and
  0.05-0.065 rad about each the other way (training +-0.05 rad).
base: full
camera:
  offset_xyz: [-0.014, -0.01]
  offset_rpy: [-0.065, -0.05]
