"""stableplace: diverse stable placements of unseen rigid objects on a plane, and regrasping.

The pipeline reads top to bottom, one sub-package per stage of the data's journey:
``objects`` (meshes) → ``sim`` (PyBullet drops, stability) → ``dataset`` (ground truth,
placement types, HDF5 storage).
"""

from stableplace.errors import StableplaceError
from stableplace.objects.rigid import RigidObject

__all__ = ["RigidObject", "StableplaceError"]
__version__ = "0.1.0"
