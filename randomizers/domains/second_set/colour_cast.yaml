name: colour_cast
description: >
  A strong colour cast: the camera's white balance 0.6-1.4 per channel (training 0.9-1.1) and the ambient light's
  tint 0.6-1.4 per channel (training 0.85-1.15), as under coloured lamps with auto white balance off.
base: full
camera:
  white_balance: [0.6, 1.4]
lighting:
  ambient_tint: [0.6, 1.4]
