name: photo_table
description: >
  The table and the floor are real photographs (a carpet strewn with objects, an office) instead of procedural
  patterns; everything else as in training (full). No training profile uses image textures.
base: full
texture:
  table_pattern: {choice: [image]}
  floor_pattern: {choice: [image]}
  image_dir: photos
