name: small_dice
description: >
  A smaller dice: 13-15 mm a side (training 16-25 mm), the same looks otherwise: fewer pixels to find it by, and
  less of the fingers' stroke taken up by it.
base: full
object:
  dice_size: [0.013, 0.015]
