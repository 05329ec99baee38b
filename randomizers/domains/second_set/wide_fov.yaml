name: wide_fov
description: >
  A wider lens: the wrist camera's vertical field of view 0.09-0.12 rad wider than nominal (training +-0.052, the
  vision module's published +-3 degrees), as with another camera module or a lens swap.
base: full
camera:
  fov_delta: [0.09, 0.12]
