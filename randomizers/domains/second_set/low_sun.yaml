name: low_sun
description: >
  Low, hard light with shadows: one directional light at elevation 0.15-0.35 rad (training 0.5-1.5) and intensity
  1.8-2.4 (training 0.3-1.6), shadows always on (training: 30% of scenes), no point or spot lights.
base: full
lighting:
  directional_count: {choice: [1]}
  point_count: {choice: [0]}
  spot_count: {choice: [0]}
  elevation: [0.15, 0.35]
  directional_intensity: [1.8, 2.4]
  shadow_prob: 1.0
