# `full` with the wrist camera mount held to +-3 mm and +-0.015 rad (the `light` profile's mount): a bracket
# whose extrinsics are calibrated, as a Gen3 vision module's ship from the factory. For scripts/perception_ceiling.py.
base: full
camera: {offset_xyz: [-0.003, 0.003], offset_rpy: [-0.015, 0.015]}
