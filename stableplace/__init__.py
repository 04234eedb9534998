"""stableplace: diverse stable placements of unseen rigid objects on a plane, and regrasping.

The pipeline reads top to bottom, one sub-package per stage of the data's journey:
``objects`` (meshes) → ``sim`` (PyBullet drops, stability) → ``dataset`` (ground truth,
placement types, HDF5 storage) → ``models`` / ``training`` (G, R, D) → ``predict``
(point cloud → placements) → ``evaluate`` (the paper's protocol) → ``grasping`` /
``regrasp`` (shared grasps, flips with a Panda).

``import stableplace`` is cheap: the sub-packages, :func:`observe`, :func:`fuse`,
:func:`segment`, :func:`predict`, :func:`plan_regrasp` and
:func:`load_pipeline` are imported on first use, so ``stableplace.predict.Pipeline()``
works after a plain ``import stableplace`` without starting PyBullet or torch before it
is needed.
"""

import importlib

from stableplace.errors import StableplaceError
from stableplace.objects.rigid import RigidObject
from stableplace.version import __version__

#: Sub-packages and modules reachable as attributes of ``stableplace``, imported lazily.
SUBMODULES = ("cli", "dataset", "demo", "evaluate", "geometry", "grasping", "models",
              "objects", "observation", "parallel", "perception", "predict", "regrasp",
              "render", "sim", "training", "weights")

#: What ``from stableplace import *`` binds: the entry points and the user-facing sub-packages.
__all__ = ["RigidObject", "StableplaceError", "__version__", "load_pipeline", "observe", "fuse",
           "segment", "plan_regrasp", "dataset", "evaluate", "geometry", "grasping", "objects",
           "predict", "regrasp", "sim"]


def __getattr__(name):
    # Lazy, so that `import stableplace` does not start PyBullet, import torch or load meshes.
    if name == "observe":
        from stableplace.observation import observe
        return observe
    if name == "fuse":
        from stableplace.perception.fusion import fuse
        return fuse
    if name == "segment":
        from stableplace.perception.segment import segment
        return segment
    if name == "plan_regrasp":
        from stableplace.regrasp.cloud_plan import plan_regrasp
        return plan_regrasp
    if name == "load_pipeline":
        from stableplace.weights import load_pipeline
        return load_pipeline
    if name in SUBMODULES:
        # import_module also binds the sub-module as an attribute of this package, so
        # __getattr__ runs once per name.
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'stableplace' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(SUBMODULES))
