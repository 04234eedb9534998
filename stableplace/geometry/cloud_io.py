"""Read and write point clouds as PLY, PCD, NPY or XYZ files.

The PLY and PCD parsers are our own, small and strict: files from scanners and other tools
carry extra per-point properties (colour, intensity, curvature, padding) that must be
skipped by their declared size, and every malformed file is reported as one
:class:`PointCloudError` line naming the file. Written files hold float64 coordinates,
except PCD, which holds float32 as PCL's point types expect.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import BinaryIO, Callable

import numpy as np

from stableplace.errors import one_line
from stableplace.geometry.pointcloud import MIN_POINTS, PointCloud, PointCloudError, validate_points
from stableplace.io import write_atomic

CLOUD_SUFFIXES = (".ply", ".pcd", ".npy", ".xyz")

#: A header longer than this is not a header: the file is something else.
_MAX_HEADER_LINES = 1000
_MAX_HEADER_LINE_BYTES = 4096

# Parsers return raw arrays; validation happens once, in read_cloud.
RawCloud = tuple[np.ndarray, "np.ndarray | None"]

# PLY scalar types and their sized aliases -> numpy type without byte order.
_PLY_TYPES = {
    "char": "i1", "int8": "i1",
    "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4",
    "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_NORMAL_NAMES = {".ply": ("nx", "ny", "nz"), ".pcd": ("normal_x", "normal_y", "normal_z")}


class _FormatError(Exception):
    """A malformed file; read_cloud adds the file name and turns it into a PointCloudError."""


# --------------------------------------------------------------------------- public API


def read_cloud(path, min_points: int = MIN_POINTS) -> PointCloud:
    """Read a PLY, PCD, NPY or XYZ file into a validated :class:`PointCloud`.

    Normals are read when the file has all three components (PLY ``nx ny nz``, PCD
    ``normal_x normal_y normal_z``, NPY/XYZ columns 4-6). NaN points of a PCD file
    (organised clouds mark missing depth so) are dropped.

    Raises:
        PointCloudError: one line naming the file, for a missing file, an unknown suffix,
            a corrupt or truncated file, or any problem :func:`validate_points` finds.
    """
    path = Path(path)
    reader = _handler_for(_READERS, path)
    if not path.exists():
        raise PointCloudError(f"{path}: no such file")
    if not path.is_file():
        raise PointCloudError(f"{path}: is not a file")
    points, normals = _run_reader(reader, path)
    points, normals = validate_points(points, normals, label=str(path), min_points=min_points)
    return PointCloud(points, normals, min_points=min_points)


def is_cloud_file(path) -> bool:
    """Whether ``path`` names a point-cloud file: a .pcd, .npy or .xyz, or a .ply that
    declares no faces (a .ply with faces is a mesh). A file that cannot be read as a PLY
    header counts as a cloud, so that :func:`read_cloud` says what is wrong with it."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES or not path.is_file():
        return False
    if suffix != ".ply":
        return True
    try:
        with path.open("rb") as stream:
            _, elements = _read_ply_header(stream)
    except (_FormatError, OSError, ValueError):
        return True
    return not any(e["name"] == "face" and e["count"] > 0 for e in elements)


def write_cloud(cloud: PointCloud, path, binary: bool = True) -> None:
    """Write a cloud atomically (temporary file in the same folder, then ``os.replace``).

    ``binary`` selects binary or ASCII PLY/PCD; NPY is always binary and XYZ always text.

    Raises:
        PointCloudError: for an unknown suffix or a folder that cannot be written.
    """
    path = Path(path)
    writer = _handler_for(_WRITERS, path)
    if not path.parent.is_dir():
        raise PointCloudError(f"{path}: folder {path.parent} does not exist")
    try:
        write_atomic(path, lambda stream: writer(cloud, stream, binary))
    except OSError as exc:
        raise PointCloudError(f"{path}: cannot write ({one_line(exc)})") from exc


def _handler_for(handlers: dict, path: Path):
    handler = handlers.get(path.suffix.lower())
    if handler is None:
        supported = ", ".join(CLOUD_SUFFIXES)
        raise PointCloudError(
            f"{path}: unknown point-cloud suffix {path.suffix!r} (supported: {supported})"
        )
    return handler


def _run_reader(reader: Callable[[Path], RawCloud], path: Path) -> RawCloud:
    """Call a parser, turning every way a corrupt file can fail into one PointCloudError."""
    try:
        return reader(path)
    except PointCloudError:
        raise
    except _FormatError as exc:
        raise PointCloudError(f"{path}: {one_line(exc)}") from exc
    except UnicodeDecodeError as exc:
        raise PointCloudError(f"{path}: not a text file ({one_line(exc)})") from exc
    except (ValueError, TypeError, IndexError, KeyError, EOFError, OSError) as exc:
        # np.frombuffer, np.load, float() and int() report corrupt data this way.
        raise PointCloudError(f"{path}: corrupt or truncated file ({one_line(exc)})") from exc


def _read_header_line(stream: BinaryIO, kind: str) -> str:
    raw = stream.readline(_MAX_HEADER_LINE_BYTES)
    if not raw:
        raise _FormatError(f"truncated {kind} header (no end of header found)")
    if not raw.endswith(b"\n") and len(raw) == _MAX_HEADER_LINE_BYTES:
        raise _FormatError(f"not a {kind} file (header line too long)")
    try:
        return raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise _FormatError(f"not a {kind} file (binary data in the header)") from None


def _read_exact(stream: BinaryIO, n_bytes: int, what: str) -> bytes:
    data = stream.read(n_bytes)
    if len(data) < n_bytes:
        raise _FormatError(
            f"truncated file: {what} need {n_bytes} bytes, found {len(data)}"
        )
    return data


def _split_normals(columns: dict[str, np.ndarray], normal_names: tuple[str, ...]) -> RawCloud:
    """Stack x, y, z (and the normal columns when all three exist) into (N, 3) arrays."""
    missing = [name for name in ("x", "y", "z") if name not in columns]
    if missing:
        raise _FormatError(f"no {'/'.join(missing)} coordinate in the file")
    points = _stack_columns(columns, ("x", "y", "z"))
    if not all(name in columns for name in normal_names):
        return points, None
    return points, _stack_columns(columns, normal_names)


def _stack_columns(columns: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray:
    return np.stack([np.asarray(columns[name], dtype=np.float64) for name in names], axis=1)


def _parse_text_rows(lines: list[str], n_columns: int, what: str) -> np.ndarray:
    rows = [line.split() for line in lines]
    for number, row in enumerate(rows, start=1):
        if len(row) != n_columns:
            raise _FormatError(f"{what} {number}: expected {n_columns} values, found {len(row)}")
    return np.array(rows, dtype=np.float64).reshape(len(rows), n_columns)


# --------------------------------------------------------------------------- PLY


def _read_ply(path: Path) -> RawCloud:
    with path.open("rb") as stream:
        byte_order, elements = _read_ply_header(stream)
        if byte_order is None:
            return _read_ply_ascii(stream, elements)
        return _read_ply_binary(stream, elements, byte_order)


def _read_ply_header(stream: BinaryIO) -> tuple[str | None, list[dict]]:
    """Parse the header into the byte order (None for ASCII) and the declared elements.

    Each element is ``{"name", "count", "properties": [(name, numpy type or None for a list)]}``.
    """
    if stream.readline(8).strip() != b"ply":
        raise _FormatError("not a PLY file (the first line is not 'ply')")
    byte_order: str | None = None
    seen_format = False
    elements: list[dict] = []
    for _ in range(_MAX_HEADER_LINES):
        words = _read_header_line(stream, "PLY").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            if not seen_format:
                raise _FormatError("PLY header has no 'format' line")
            return byte_order, elements
        if words[0] == "format":
            byte_order = _ply_byte_order(words)
            seen_format = True
        elif words[0] == "element" and len(words) == 3:
            count = _non_negative_int(words[2], "element count")
            elements.append({"name": words[1], "count": count, "properties": []})
        elif words[0] == "property" and elements:
            elements[-1]["properties"].append(_ply_property(words))
        else:
            raise _FormatError(f"unexpected PLY header line {' '.join(words)!r}")
    raise _FormatError(f"PLY header longer than {_MAX_HEADER_LINES} lines")


def _ply_byte_order(words: list[str]) -> str | None:
    if len(words) != 3 or words[1] not in _PLY_FORMATS:
        raise _FormatError(
            f"unknown PLY format {' '.join(words[1:])!r} "
            "(expected ascii, binary_little_endian or binary_big_endian)"
        )
    return _PLY_FORMATS[words[1]]


def _ply_property(words: list[str]) -> tuple[str, str | None]:
    """(name, numpy type); the type is None for a list property, whose size varies."""
    if len(words) == 5 and words[1] == "list":
        return words[4], None
    if len(words) == 3 and words[1] in _PLY_TYPES:
        return words[2], _PLY_TYPES[words[1]]
    raise _FormatError(f"unsupported PLY property {' '.join(words[1:])!r}")


def _non_negative_int(text: str, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise _FormatError(f"bad {what} {text!r}") from None
    if value < 0:
        raise _FormatError(f"negative {what} {value}")
    return value


def _vertex_element(elements: list[dict]) -> tuple[list[dict], dict]:
    """The elements declared before 'vertex', and 'vertex' itself."""
    for position, element in enumerate(elements):
        if element["name"] == "vertex":
            if any(ptype is None for _, ptype in element["properties"]):
                raise _FormatError("PLY vertex element has a list property; not supported")
            return elements[:position], element
    raise _FormatError("PLY file has no vertex element")


def _read_ply_ascii(stream: BinaryIO, elements: list[dict]) -> RawCloud:
    before, vertex = _vertex_element(elements)
    # In ASCII every element instance is one line, lists included, so skipping is easy.
    lines = [line for line in stream.read().decode("ascii").splitlines() if line.strip()]
    n_skip = sum(element["count"] for element in before)
    vertex_lines = lines[n_skip : n_skip + vertex["count"]]
    if len(vertex_lines) < vertex["count"]:
        raise _FormatError(
            f"truncated file: {vertex['count']} vertices declared, {len(vertex_lines)} found"
        )
    names = [name for name, _ in vertex["properties"]]
    table = _parse_text_rows(vertex_lines, len(names), "vertex")
    columns = {name: table[:, column] for column, name in enumerate(names)}
    return _split_normals(columns, _NORMAL_NAMES[".ply"])


def _read_ply_binary(stream: BinaryIO, elements: list[dict], byte_order: str) -> RawCloud:
    before, vertex = _vertex_element(elements)
    for element in before:
        _skip_fixed_size_element(stream, element, byte_order)
    record = _ply_record_dtype(vertex, byte_order)
    n_vertices = vertex["count"]
    data = _read_exact(stream, record.itemsize * n_vertices, f"{n_vertices} vertices")
    table = np.frombuffer(data, dtype=record, count=n_vertices)
    return _split_normals({name: table[name] for name in record.names}, _NORMAL_NAMES[".ply"])


def _skip_fixed_size_element(stream: BinaryIO, element: dict, byte_order: str) -> None:
    # A list property before the vertices would mean parsing every instance to find where
    # the vertices start; no common tool writes files that way.
    if any(ptype is None for _, ptype in element["properties"]):
        raise _FormatError(
            f"binary PLY element {element['name']!r} with list properties comes before "
            "'vertex'; not supported"
        )
    size = _ply_record_dtype(element, byte_order).itemsize * element["count"]
    _read_exact(stream, size, f"element {element['name']!r}")


def _ply_record_dtype(element: dict, byte_order: str) -> np.dtype:
    names = [name for name, _ in element["properties"]]
    if len(set(names)) != len(names):
        raise _FormatError(f"PLY element {element['name']!r} has duplicate property names")
    return np.dtype([(name, byte_order + ptype) for name, ptype in element["properties"]])


def _write_ply(cloud: PointCloud, stream: BinaryIO, binary: bool) -> None:
    names = ["x", "y", "z"] + (list(_NORMAL_NAMES[".ply"]) if cloud.normals is not None else [])
    header = [
        "ply",
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
        "comment written by stableplace",
        f"element vertex {len(cloud)}",
        *(f"property double {name}" for name in names),
        "end_header",
    ]
    stream.write(("\n".join(header) + "\n").encode("ascii"))
    _write_table(stream, _cloud_table(cloud), binary, "<f8", "%.17g")


def _cloud_table(cloud: PointCloud) -> np.ndarray:
    if cloud.normals is None:
        return cloud.points
    return np.hstack([cloud.points, cloud.normals])


def _write_table(
    stream: BinaryIO, table: np.ndarray, binary: bool, binary_type: str, text_format: str
) -> None:
    if binary:
        stream.write(np.ascontiguousarray(table, dtype=binary_type).tobytes())
    else:
        np.savetxt(stream, table.astype(binary_type), fmt=text_format, delimiter=" ")


# --------------------------------------------------------------------------- PCD


def _read_pcd(path: Path) -> RawCloud:
    with path.open("rb") as stream:
        header = _read_pcd_header(stream)
        fields = _pcd_fields(header)
        n_points = _pcd_point_count(header)
        if header["DATA"] == ["ascii"]:
            table = _read_pcd_ascii(stream, fields, n_points)
        elif header["DATA"] == ["binary"]:
            table = _read_pcd_binary(stream, fields, n_points)
        elif header["DATA"] == ["binary_compressed"]:
            raise _FormatError(
                "binary_compressed PCD is not supported "
                "(convert it to binary or ascii, e.g. with pcl_convert_pcd_ascii_binary)"
            )
        else:
            raise _FormatError(f"unknown PCD DATA type {' '.join(header['DATA'])!r}")
    points, normals = _split_normals(table, _NORMAL_NAMES[".pcd"])
    return _drop_nan_points(points, normals)


def _read_pcd_header(stream: BinaryIO) -> dict[str, list[str]]:
    """Header keyword -> values, up to and including the DATA line."""
    header: dict[str, list[str]] = {}
    for _ in range(_MAX_HEADER_LINES):
        line = _read_header_line(stream, "PCD")
        if not line or line.startswith("#"):
            continue
        keyword, *values = line.split()
        header[keyword.upper()] = values
        if keyword.upper() == "DATA":
            _check_pcd_version(header)
            return header
    raise _FormatError(f"not a PCD file (no DATA line in {_MAX_HEADER_LINES} header lines)")


def _check_pcd_version(header: dict[str, list[str]]) -> None:
    version = header.get("VERSION")
    if version is None:
        raise _FormatError("not a PCD file (no VERSION line)")
    if version not in (["0.7"], [".7"]):
        raise _FormatError(f"PCD version {' '.join(version)} is not supported (only 0.7)")


def _pcd_fields(header: dict[str, list[str]]) -> list[tuple[str, np.dtype, int]]:
    """(unique name, numpy type, count) per field; repeated names (PCL's '_' padding) renamed."""
    for keyword in ("FIELDS", "SIZE", "TYPE"):
        if keyword not in header:
            raise _FormatError(f"PCD header has no {keyword} line")
    names, sizes, types = header["FIELDS"], header["SIZE"], header["TYPE"]
    counts = header.get("COUNT", ["1"] * len(names))
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise _FormatError("PCD FIELDS, SIZE, TYPE and COUNT have different lengths")
    fields = []
    seen: set[str] = set()
    for position, (name, size, ptype, count) in enumerate(zip(names, sizes, types, counts)):
        unique = name if name not in seen else f"_duplicate{position}_{name}"
        seen.add(unique)
        fields.append((unique, _pcd_dtype(ptype, size), _non_negative_int(count, "COUNT")))
    return fields


def _pcd_dtype(ptype: str, size: str) -> np.dtype:
    kind = {"F": "f", "I": "i", "U": "u"}.get(ptype.upper())
    valid_sizes = ("4", "8") if kind == "f" else ("1", "2", "4", "8")
    if kind is None or size not in valid_sizes:
        raise _FormatError(f"unsupported PCD field type {ptype} of size {size}")
    return np.dtype(f"<{kind}{size}")


def _pcd_point_count(header: dict[str, list[str]]) -> int:
    def number(keyword: str) -> int:
        return _non_negative_int(" ".join(header[keyword]), keyword)

    if "POINTS" in header:
        return number("POINTS")
    if "WIDTH" in header and "HEIGHT" in header:
        return number("WIDTH") * number("HEIGHT")
    raise _FormatError("PCD header has neither POINTS nor WIDTH and HEIGHT")


def _read_pcd_ascii(stream: BinaryIO, fields: list, n_points: int) -> dict[str, np.ndarray]:
    lines = [line for line in stream.read().decode("ascii").splitlines() if line.strip()]
    if len(lines) < n_points:
        raise _FormatError(f"truncated file: {n_points} points declared, {len(lines)} found")
    table = _parse_text_rows(lines[:n_points], sum(count for _, _, count in fields), "point")
    columns, start = {}, 0
    for name, _, count in fields:
        # Only single-valued fields can be coordinates or normals; others are skipped anyway.
        if count == 1:
            columns[name] = table[:, start]
        start += count
    return columns


def _read_pcd_binary(stream: BinaryIO, fields: list, n_points: int) -> dict[str, np.ndarray]:
    record = np.dtype(
        [(name, dtype) if count == 1 else (name, dtype, (count,)) for name, dtype, count in fields]
    )
    data = _read_exact(stream, record.itemsize * n_points, f"{n_points} points")
    table = np.frombuffer(data, dtype=record, count=n_points)
    return {name: table[name] for name, _, count in fields if count == 1}


def _drop_nan_points(points: np.ndarray, normals: np.ndarray | None) -> RawCloud:
    keep = ~np.isnan(points).any(axis=1)
    if len(points) and not keep.any():
        raise _FormatError(f"all {len(points)} points are NaN")
    return points[keep], None if normals is None else normals[keep]


def _write_pcd(cloud: PointCloud, stream: BinaryIO, binary: bool) -> None:
    names = ["x", "y", "z"] + (list(_NORMAL_NAMES[".pcd"]) if cloud.normals is not None else [])
    header = [
        "# .PCD v0.7 - Point Cloud Data file format (written by stableplace)",
        "VERSION 0.7",
        f"FIELDS {' '.join(names)}",
        f"SIZE {' '.join(['4'] * len(names))}",
        f"TYPE {' '.join(['F'] * len(names))}",
        f"COUNT {' '.join(['1'] * len(names))}",
        f"WIDTH {len(cloud)}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {len(cloud)}",
        f"DATA {'binary' if binary else 'ascii'}",
    ]
    stream.write(("\n".join(header) + "\n").encode("ascii"))
    # float32 with 9 significant digits round-trips every float32 exactly.
    _write_table(stream, _cloud_table(cloud), binary, "<f4", "%.9g")


# --------------------------------------------------------------------------- NPY


_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"


def _read_npy(path: Path) -> RawCloud:
    # Check the magic ourselves: np.load would take any other file for a pickle and
    # report "pickled data", which misleads the user.
    with path.open("rb") as stream:
        magic = stream.read(len(_NPY_MAGIC))
    if magic.startswith(_ZIP_MAGIC):
        raise _FormatError("is an .npz archive, not a single .npy array")
    if magic != _NPY_MAGIC:
        raise _FormatError("not a .npy file (bad magic bytes)")
    array = np.load(path, allow_pickle=False)
    if array.dtype.kind not in "iuf":
        raise _FormatError(f"array has dtype {array.dtype}, expected floats")
    if array.ndim != 2 or array.shape[1] not in (3, 6):
        raise _FormatError(
            f"array has shape {array.shape}, expected (N, 3) or (N, 6) (xyz + normals)"
        )
    return _split_columns(array.astype(np.float64))


def _split_columns(table: np.ndarray) -> RawCloud:
    return table[:, :3], (table[:, 3:6] if table.shape[1] == 6 else None)


def _write_npy(cloud: PointCloud, stream: BinaryIO, binary: bool) -> None:
    del binary  # NPY has no text form
    np.save(stream, _cloud_table(cloud).astype(np.float64), allow_pickle=False)


# --------------------------------------------------------------------------- XYZ

_XYZ_SEPARATOR = re.compile(r"[\s,]+")


def _read_xyz(path: Path) -> RawCloud:
    rows = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        content = line.split("#", 1)[0].strip()
        if not content:
            continue
        values = _XYZ_SEPARATOR.split(content)
        if len(values) not in (3, 6) or (rows and len(values) != len(rows[0])):
            expected = f"{len(rows[0])}" if rows else "3 or 6"
            raise _FormatError(f"line {number}: expected {expected} numbers, found {len(values)}")
        try:
            rows.append([float(value) for value in values])
        except ValueError:
            raise _FormatError(f"line {number}: not a number in {content!r}") from None
    if not rows:
        return np.empty((0, 3)), None
    return _split_columns(np.array(rows, dtype=np.float64))


def _write_xyz(cloud: PointCloud, stream: BinaryIO, binary: bool) -> None:
    del binary  # XYZ has no binary form
    columns = "x y z nx ny nz" if cloud.normals is not None else "x y z"
    stream.write(f"# {columns} (metres)\n".encode("ascii"))
    np.savetxt(stream, _cloud_table(cloud), fmt="%.17g", delimiter=" ")


_READERS: dict[str, Callable[[Path], RawCloud]] = {
    ".ply": _read_ply,
    ".pcd": _read_pcd,
    ".npy": _read_npy,
    ".xyz": _read_xyz,
}
_WRITERS: dict[str, Callable[[PointCloud, BinaryIO, bool], None]] = {
    ".ply": _write_ply,
    ".pcd": _write_pcd,
    ".npy": _write_npy,
    ".xyz": _write_xyz,
}
