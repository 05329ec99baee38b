# `full` with the wrist camera mount held to +-5 mm and +-0.025 rad (half of `full`'s). For
# scripts/perception_ceiling.py.
base: full
camera: {offset_xyz: [-0.005, 0.005], offset_rpy: [-0.025, 0.025]}
