"""Gymnasium environments of the UAV-assisted THz HetNet (needs the ``train`` extra).

Importing this package registers two ids:

* ``thzcore/UavThz-v0`` -- :class:`UavThzEnv`, the full variant (default): point-mass
  UAV with velocity, topology changing as in docs/model.md#network-dynamics;
* ``thzcore/UavThzPaper-v0`` -- :class:`UavThzPaperEnv`, the paper's Algorithm 1
  setting: fixed topology, 10 bounded displacements from a given start point.

``gymnasium.make("thzcore.envs:thzcore/UavThz-v0")`` imports and registers in one go.
:class:`UavThzVectorEnv` steps N copies of the full variant with one core call
(``thzcore.envs.sb3.UavThzSb3VecEnv``: the same as a stable-baselines3 ``VecEnv``; that
module imports SB3, this package does not).
``import thzcore`` does not import this package, so the core works without gymnasium.
"""

from gymnasium.envs.registration import register, registry

from ..kinematics import MotionStep, accel_step, displacement_step
from ..topology import TopologyChange, TopologyProcess
from .full import UavThzEnv
from .paper import UavThzPaperEnv
from .vector import UavThzVectorEnv

FULL_ID = "thzcore/UavThz-v0"
PAPER_ID = "thzcore/UavThzPaper-v0"

# The envs truncate their own episodes (step count / topology changes), so no TimeLimit.
for _id, _entry in ((FULL_ID, "thzcore.envs.full:UavThzEnv"), (PAPER_ID, "thzcore.envs.paper:UavThzPaperEnv")):
    if _id not in registry:
        register(id=_id, entry_point=_entry)

__all__ = [
    "FULL_ID",
    "PAPER_ID",
    "MotionStep",
    "TopologyChange",
    "TopologyProcess",
    "UavThzEnv",
    "UavThzPaperEnv",
    "UavThzVectorEnv",
    "accel_step",
    "displacement_step",
]
