name: cluttered_table
description: >
  A cluttered table: 5-6 distractor blocks around the dice (training 0-4), as on a bench nobody cleared.
base: full
object:
  distractors: {choice: [5, 6]}
