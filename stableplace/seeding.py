"""Seeds derived from names, the same in every process, worker count and order.

Python's ``hash`` of a string is salted per process; CRC-32 of its UTF-8 bytes is not.
"""

from __future__ import annotations

import zlib

import numpy as np


def name_key(name: str) -> int:
    """A process-independent integer in [0, 2³²) for ``name``."""
    return zlib.crc32(name.encode("utf-8"))


def object_seed(seed: int, name: str) -> np.random.SeedSequence:
    """The seed of one named object in a run seeded with ``seed``."""
    return np.random.SeedSequence([int(seed), name_key(name)])


def object_rng(seed: int, name: str) -> np.random.Generator:
    """A generator of :func:`object_seed`."""
    return np.random.default_rng(object_seed(seed, name))
