name: ray_traced
description: >
  The wrist camera renders with SAPIEN's path tracer (rt-fast: 2 samples a pixel, depth 1, no denoiser):
  soft shadows, indirect light and Monte Carlo noise; the scene is randomized as in training (full), which
  renders with the rasterizer only.
base: full
render: {shader: rt-fast}
