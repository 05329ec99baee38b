name: dim_warm_light
description: >
  A dim room under warm light: ambient 0.03-0.08 (training 0.1-0.5), one directional light at 0.15-0.3
  (training 0.3-1.6), colour temperature 1900-2500 K (training 2700-7500 K), no point or spot lights.
base: full
lighting:
  ambient: [0.03, 0.08]
  directional_count: {choice: [1]}
  point_count: {choice: [0]}
  spot_count: {choice: [0]}
  directional_intensity: [0.15, 0.3]
  temperature: [1900.0, 2500.0]
