"""Object specs: how a command line names a part, as a file or as a catalog part.

A spec is either a path to a mesh/URDF file (or, where several parts are wanted, a folder
of them) or ``category[:seed]``, a catalog part: the category's test-range instance when
the category has a test split, else its training-range one, seed 0 unless given. Every
command resolves specs here, so that they all read the same text the same way.
"""

from __future__ import annotations

from pathlib import Path

from stableplace.errors import StableplaceError
from stableplace.objects.rigid import RigidObject

SPEC_HELP = "a mesh/URDF file or a catalog part category[:seed]"


def looks_like_path(text: str) -> bool:
    """True for text a user meant as a file name (a folder separator or a suffix)."""
    return "/" in text or "\\" in text or bool(Path(text).suffix)


def parse_catalog_spec(text: str, default_seed: int = 0) -> tuple[str, int]:
    """``"t_nut:3"`` → ``("t_nut", 3)``; ``"t_nut"`` → ``("t_nut", default_seed)``."""
    category, colon, seed = text.partition(":")
    if not colon:
        return category, default_seed
    try:
        value = int(seed)
    except ValueError:
        value = -1
    if value < 0:
        raise StableplaceError(f"{text!r}: the seed after ':' must be a non-negative "
                               "integer (category[:seed])")
    return category, value


def catalog_part(text: str, default_seed: int = 0) -> RigidObject:
    """The catalog part of a ``category[:seed]`` spec (test range if the category has it)."""
    from stableplace.objects.catalog import get_category, make_part
    name, seed = parse_catalog_spec(text, default_seed)
    category = get_category(name)          # raises UnknownNameError with the known names
    return make_part(name, seed, "test" if "test" in category.splits else "train")


def resolve_object(spec: str | Path | RigidObject, scale: float = 1.0,
                   default_seed: int = 0) -> RigidObject:
    """One part from a spec (see the module docstring).

    ``scale`` is a file's unit (0.001 for millimetres) or a catalog part's size factor.

    Raises:
        StableplaceError: a missing file, an unreadable mesh, an unknown category.
    """
    if isinstance(spec, RigidObject):
        return spec
    text = str(spec)
    if Path(text).expanduser().exists() or looks_like_path(text):
        from stableplace.objects.meshio import load_object
        return load_object(text, scale=scale)      # a missing file: MeshError, one line
    part = catalog_part(text, default_seed)
    return part if scale == 1.0 else part.scaled(scale)


def resolve_objects(specs: str | list[str], scale: float = 1.0,
                    default_seed: int = 0) -> list[RigidObject]:
    """The parts of a comma list (or list) of specs; a folder stands for its meshes (named
    ``folder/stem``, as :func:`stableplace.objects.meshio.load_objects` names them).

    Raises:
        StableplaceError: no spec given, or a spec that :func:`resolve_object` rejects.
    """
    from stableplace.objects.meshio import load_objects
    items = split_list(specs) if isinstance(specs, str) else [str(s) for s in specs]
    parts: list[RigidObject] = []
    for item in items:
        if Path(item).expanduser().exists():
            parts.extend(load_objects([item], scale=scale))
        elif looks_like_path(item):
            raise StableplaceError(f"no such file or folder: {item} (give {SPEC_HELP}, "
                                   "or a folder of meshes)")
        else:
            parts.append(resolve_object(item, scale, default_seed))
    if not parts:
        raise StableplaceError("no objects given")
    return parts


def split_list(text: str | list[str] | None) -> list[str]:
    """The items of a comma-separated list (the command line's one list style); a list of
    such texts (an option given several times) is joined. Blank items are dropped."""
    texts = [text] if isinstance(text, str) else list(text or [])
    return [item.strip() for t in texts for item in str(t).split(",") if item.strip()]
