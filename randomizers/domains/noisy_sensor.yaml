name: noisy_sensor
description: >
  A noisy sensor, milder than degraded_sensor: Gaussian noise 0.035-0.05 (training 0-0.03), blur sigma 0.8-1.0 px
  (training 0-0.8), every frame JPEG-compressed at quality 25-40 (training: half the frames, 40-95).
base: full
camera:
  noise_std: [0.035, 0.05]
  blur_sigma: [0.8, 1.0]
  jpeg_prob: 1.0
  jpeg_quality: [25.0, 40.0]
