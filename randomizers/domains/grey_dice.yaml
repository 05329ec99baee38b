name: grey_dice
description: >
  A low-contrast dice: a dark, muted body (each channel 0.2-0.4; training 0.45-1.0, or dark with light pips in a
  quarter of the episodes) with pale pips (0.5-0.7), never inverted.
base: full
object:
  body_rgb: [0.2, 0.4]
  pip_rgb: [0.5, 0.7]
  inverted_prob: 0.0
