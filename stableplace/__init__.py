"""stableplace: diverse stable placements of unseen rigid objects on a plane, and regrasping.

The pipeline reads top to bottom, one sub-package per stage of the data's journey:
``objects`` (meshes) → ``sim`` (PyBullet drops, stability) → ``dataset`` (ground truth,
placement types, HDF5 storage).
"""

from stableplace.errors import StableplaceError
from stableplace.objects.rigid import RigidObject

__all__ = ["RigidObject", "StableplaceError", "load_pipeline", "observe"]


def __getattr__(name):
    # Lazy, so that `import stableplace` does not start PyBullet or load meshes.
    if name == "observe":
        from stableplace.observation import observe
        return observe
    if name == "load_pipeline":
        from stableplace.weights import load_pipeline
        return load_pipeline
    raise AttributeError(f"module 'stableplace' has no attribute {name!r}")
from stableplace.version import __version__  # noqa: E402, F401
