name: glossy_table
description: >
  A glossy, metallic table: metallic 0.6-0.9 (training 0-0.3), specular 0.8-1.0 (training 0-0.7), roughness 0.05-0.2
  (training 0.3-1.0), so the lights' highlights and reflections move with the camera.
base: full
texture:
  metallic: [0.6, 0.9]
  specular: [0.8, 1.0]
  roughness: [0.05, 0.2]
