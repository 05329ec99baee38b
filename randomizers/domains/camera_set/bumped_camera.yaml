name: bumped_camera
description: >
  Moved one way and turned the other: 8-12 mm along each optical axis (training +-10 mm) and 0.06-0.08 rad about
  each, negative (training +-0.05 rad).
base: full
camera:
  offset_xyz: [0.008, 0.012]
  offset_rpy: [-0.08, -0.06]
