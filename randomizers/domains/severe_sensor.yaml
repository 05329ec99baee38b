name: severe_sensor
description: >
  A failing sensor, harsher than degraded_sensor: Gaussian noise 0.08-0.1 (training 0-0.03), blur sigma 1.5-1.9 px
  (training 0-0.8), every frame JPEG-compressed at quality 6-12 (training: half the frames, 40-95).
base: full
camera:
  noise_std: [0.08, 0.1]
  blur_sigma: [1.5, 1.9]
  jpeg_prob: 1.0
  jpeg_quality: [6.0, 12.0]
