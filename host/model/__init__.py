"""umarm arm model: morphology files, PoE kinematics, McKibben energy, statics, stiffness, compliance.

Pure numpy/scipy; the only I/O is reading the morphology TOML (host/model/morphology_file.py).
The public API is documented in host/model/README.md.
"""

from host.model.arm import LEADING_MUSCLES, TRAILING_MUSCLES, ArmModel, JointFrames, ModelState, load_arm
from host.model.compliance import vec_sym3
from host.model.kinematics import Pose
from host.model.mckibben import dvolume_dL, tension, volume
from host.model.model_errors import EquilibriumError, ModelInputError
from host.model.morphology import N_AXES, N_LINKS, N_MUSCLES, N_UJOINTS, Link, Morphology, MuscleType, UJoint
from host.model.morphology_file import builtin_arms, load_morphology, parse_morphology

__all__ = [
    "LEADING_MUSCLES", "N_AXES", "N_LINKS", "N_MUSCLES", "N_UJOINTS", "TRAILING_MUSCLES", "ArmModel",
    "EquilibriumError", "JointFrames", "Link", "ModelInputError", "ModelState", "Morphology", "MuscleType",
    "Pose", "UJoint", "builtin_arms", "dvolume_dL", "load_arm", "load_morphology", "parse_morphology",
    "tension", "vec_sym3", "volume",
]
