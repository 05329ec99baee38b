name: dusk_light
description: >
  Dusk, milder than dim_warm_light: ambient 0.05-0.09 (training 0.1-0.5), one directional light at 0.2-0.3
  (training 0.3-1.6), colour temperature 2200-2700 K (training 2700-7500 K), no point or spot lights.
base: full
lighting:
  ambient: [0.05, 0.09]
  directional_count: {choice: [1]}
  point_count: {choice: [0]}
  spot_count: {choice: [0]}
  directional_intensity: [0.2, 0.3]
  temperature: [2200.0, 2700.0]
