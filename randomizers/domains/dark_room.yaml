name: dark_room
description: >
  A nearly dark room, harsher than dim_warm_light: ambient 0.01-0.03 (training 0.1-0.5), one directional light at
  0.06-0.12 (training 0.3-1.6), colour temperature 1900-2300 K (training 2700-7500 K), no point or spot lights.
base: full
lighting:
  ambient: [0.01, 0.03]
  directional_count: {choice: [1]}
  point_count: {choice: [0]}
  spot_count: {choice: [0]}
  directional_intensity: [0.06, 0.12]
  temperature: [1900.0, 2300.0]
