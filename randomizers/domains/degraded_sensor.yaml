name: degraded_sensor
description: >
  A poor sensor link: Gaussian noise 0.05-0.08 (training 0-0.03), blur sigma 1.0-1.6 px (training 0-0.8), every
  frame JPEG-compressed at quality 8-20 (training: half the frames, 40-95).
base: full
camera:
  noise_std: [0.05, 0.08]
  blur_sigma: [1.0, 1.6]
  jpeg_prob: 1.0
  jpeg_quality: [8.0, 20.0]
