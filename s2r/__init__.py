"""s2r: sim-to-real transfer for vision-based grasping (Kinova Gen3, ManiSkill3).

``import s2r`` is light: no simulator. ``import s2r.tasks`` (or ``s2r.envs``, or the CLI commands that run the
simulator) registers GraspDice-v1 with gymnasium; ``s2r.contract``, ``s2r.models``, ``s2r.deploy`` and ``s2r.gap``
run on a robot's computer without ManiSkill or SAPIEN.
"""

__version__ = "0.2.0"
