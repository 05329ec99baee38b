name: overexposed
description: >
  An over-exposed, washed-out camera: exposure 1.7-2.4 (training 0.7-1.4), gamma 1.3-1.6 (training 0.8-1.25).
base: full
camera:
  exposure: {loguniform: [1.7, 2.4]}
  gamma: [1.3, 1.6]
