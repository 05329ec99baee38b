"""s2r: sim-to-real transfer for vision-based grasping (Kinova Gen3, ManiSkill3).

``import s2r`` registers GraspDice-v1 with gymnasium when ManiSkill is installed. On a robot's computer without
ManiSkill or SAPIEN, ``s2r.deploy`` and ``s2r.gap`` still import.
"""

__version__ = "0.1.0"

try:
    from s2r import tasks as _tasks  # noqa: F401  (registers GraspDice-v1 and kinova_gen3)
except ImportError as e:  # a deployment install without the simulator
    if (e.name or "").split(".")[0] not in ("mani_skill", "sapien"):
        raise
