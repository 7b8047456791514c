"""Checks of a PCD file (Point Cloud Library format) before Open3D reads it.

Open3D's PCD reader trusts its header: a ``COUNT`` that is not a positive integer, a ``SIZE`` that does not
match the data, or a compressed block whose stated size is not what the fields need make it index past its
buffers, and the process dies with a segmentation fault that no Python handler can catch (a mutated
``COUNT 1 nan 1`` did, in ``bench/fuzz.py``). :func:`check_pcd` validates everything Open3D relies on, so
that Open3D only ever sees a self-consistent file:

- the header keywords, each once, in the order of the PCD specification (``VERSION``, ``FIELDS``, ``SIZE``,
  ``TYPE``, ``COUNT``, ``WIDTH``, ``HEIGHT``, ``VIEWPOINT``, ``POINTS``, ``DATA``; ``VERSION``, ``COUNT``
  and ``VIEWPOINT`` optional), no unknown or over-long line, no NUL byte;
- one ``SIZE`` (1, 2, 4 or 8), ``TYPE`` (``I``, ``U`` or ``F``) and ``COUNT`` (>= 1) per field, and
  fields ``x``, ``y``, ``z``;
- ``WIDTH`` x ``HEIGHT`` = ``POINTS``, and the points' bytes within the memory limit;
- ``DATA ascii``: exactly ``POINTS`` rows, each with one number per field element and finite x, y, z;
  ``DATA binary``: the bytes the points need; ``DATA binary_compressed``: a compressed block that fits in
  the file and decompresses to exactly the bytes the points need.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..memory import MemoryLimitError, check_memory
from .text import parse_ragged, refuse_cut_tail

#: the header keywords in the order the PCD specification gives them (COLUMNS: an old name of FIELDS)
_ORDER = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_REQUIRED = ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "POINTS", "DATA")
_DATA_KINDS = ("ascii", "binary", "binary_compressed")
#: Open3D reads header lines with a 1024-byte buffer: a longer line would be read as two
_MAX_LINE = 1000
_INT_MAX = 2**31 - 1
#: bytes Open3D and this reader hold per point while reading (Open3D's copy + the float64 result)
BYTES_PER_POINT = 48


def declared_points(path: Path, count: str, line: int) -> int:
    """The point count a PLY / PCD header declares, checked against the memory limit before anything is
    read.

    >>> declared_points(Path("c.pcd"), "50", 10)
    50
    >>> try:
    ...     declared_points(Path("c.pcd"), "-5", 10)
    ... except InputFileError as exc:
    ...     print(exc)
    c.pcd:10: negative point count -5
    """
    try:
        n = int(count)
    except ValueError:
        raise InputFileError(path, f"point count {count[:40]!r} is not an integer", line) from None
    if n < 0:
        raise InputFileError(path, f"negative point count {n}", line)
    try:
        check_memory(n * BYTES_PER_POINT, f"reading the {n} points the header declares",
                     "is the header damaged? else crop or split the cloud")
    except MemoryLimitError as exc:
        raise InputFileError(path, str(exc), line) from None
    return n


def _keyword(path: Path, token: str, line: int) -> str | None:
    """The keyword a header line starts with (None: a comment or a blank line); Open3D matches prefixes, so
    a token that only starts with a keyword (``WIDTHS``) is refused rather than misread.
    """
    if not token or token.startswith("#"):
        return None
    word = "FIELDS" if token == "COLUMNS" else token
    if word not in _ORDER:
        raise InputFileError(path, f"unknown PCD header line {token[:40]!r}: a damaged header?", line)
    return word


def _integer(path: Path, text: str, what: str, line: int, low: int = 0) -> int:
    """``text`` as an integer in [low, 2**31 - 1] (Open3D keeps these in a C ``int``)."""
    try:
        value = int(text)
    except ValueError:
        raise InputFileError(path, f"{what} {text[:40]!r} is not an integer", line) from None
    if not low <= value <= _INT_MAX:
        raise InputFileError(path, f"{what} {value} is out of range (expected {low} to {_INT_MAX})", line)
    return value


def _read_header(path: Path, head: bytes) -> tuple[dict[str, tuple[list[str], int]], int]:
    """The header's keyword lines (keyword → (values, line number)) and its length in bytes."""
    found: dict[str, tuple[list[str], int]] = {}
    pos, line = 0, 0
    while "DATA" not in found:
        nl = head.find(b"\n", pos)
        if nl < 0:
            raise InputFileError(path, "no 'DATA' line in the first 64 kB: a damaged header")
        raw, pos, line = head[pos:nl], nl + 1, line + 1
        if b"\0" in raw or len(raw) > _MAX_LINE:
            raise InputFileError(path, "a NUL byte or an over-long line in the header: a damaged header?", line)
        words = raw.decode("ascii", errors="replace").split()
        key = _keyword(path, words[0] if words else "", line)
        if key is None:
            continue
        if key in found:
            raise InputFileError(path, f"a second {key} line (first on line {found[key][1]})", line)
        later = [k for k in found if _ORDER.index(k) > _ORDER.index(key)]
        if later:
            raise InputFileError(path, f"{key} after {later[0]} (the PCD header order is {' '.join(_ORDER)})",
                                 line)
        found[key] = (words[1:], line)
    missing = [k for k in _REQUIRED if k not in found]
    if missing:
        raise InputFileError(path, f"the PCD header has no {missing[0]} line", found["DATA"][1])
    return found, pos


def _fields(path: Path, found: dict[str, tuple[list[str], int]]) -> tuple[list[str], list[int], list[int]]:
    """The field names, the byte size of each field element and the element count of each field."""
    names, fields_line = found["FIELDS"]
    if not names:
        raise InputFileError(path, "FIELDS names no field", fields_line)
    n = len(names)
    counts_line = found.get("COUNT", (["1"] * n, fields_line))
    for key, (values, line) in (("SIZE", found["SIZE"]), ("TYPE", found["TYPE"]), ("COUNT", counts_line)):
        if len(values) != n:
            raise InputFileError(path, f"{key} has {len(values)} values for the {n} FIELDS", line)
    sizes = [_integer(path, s, "SIZE", found["SIZE"][1], 1) for s in found["SIZE"][0]]
    bad = next((s for s in sizes if s not in (1, 2, 4, 8)), None)
    if bad is not None:
        raise InputFileError(path, f"SIZE {bad} is not 1, 2, 4 or 8", found["SIZE"][1])
    bad_type = next((t for t in found["TYPE"][0] if t not in ("I", "U", "F")), None)
    if bad_type is not None:
        raise InputFileError(path, f"TYPE {bad_type[:40]!r} is not I, U or F", found["TYPE"][1])
    counts = [_integer(path, c, "COUNT", counts_line[1], 1) for c in counts_line[0]]
    if not {"x", "y", "z"} <= set(names):
        raise InputFileError(path, "FIELDS has no x, y and z", fields_line)
    return names, sizes, counts


def check_pcd(path: str | Path) -> int:
    r"""Check a PCD file against everything Open3D's reader relies on; returns the declared point count.

    Parameters
    ----------
    path : str or Path
        The PCD file (names it in errors; the data is read from it).

    Returns
    -------
    int
        The number of points the header declares.

    Raises
    ------
    InputFileError
        Any inconsistency, naming the header line (or the data row).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> head = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.pcd"
    >>> _ = p.write_bytes(head + b"0 0 0\n1 2 3\n")
    >>> check_pcd(p)
    2
    >>> _ = p.write_bytes(head.replace(b"F F F", b"F F F\nCOUNT 1 nan 1") + b"0 0 0\n1 2 3\n")
    >>> try:
    ...     check_pcd(p)
    ... except InputFileError as exc:
    ...     print(exc.line, exc.message)
    4 COUNT 'nan' is not an integer
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    found, header_bytes = _read_header(path, head)
    names, sizes, counts = _fields(path, found)
    width = _integer(path, (found["WIDTH"][0] or [""])[0], "WIDTH", found["WIDTH"][1])
    height = _integer(path, (found["HEIGHT"][0] or [""])[0], "HEIGHT", found["HEIGHT"][1])
    points_line = found["POINTS"][1]
    n = declared_points(path, (found["POINTS"][0] or [""])[0], points_line)
    _integer(path, str(n), "POINTS", points_line)
    if width * height != n:
        raise InputFileError(path, f"WIDTH x HEIGHT = {width} x {height} is not POINTS {n}", points_line)
    kind_words, data_line = found["DATA"]
    kind = kind_words[0] if len(kind_words) == 1 else " ".join(kind_words)
    if kind not in _DATA_KINDS:
        raise InputFileError(path, f"DATA {kind[:40]!r} is not ascii, binary or binary_compressed", data_line)
    point_bytes = sum(s * c for s, c in zip(sizes, counts, strict=True))
    if n * point_bytes > _INT_MAX:
        raise InputFileError(path, f"{n} points of {point_bytes} bytes are over 2 GB", points_line)
    if kind == "ascii":
        _check_ascii(path, header_bytes, data_line, n, sum(counts), names, counts)
    else:
        _check_binary(path, header_bytes, data_line, n * point_bytes, kind)
    return n


def _check_binary(path: Path, header_bytes: int, data_line: int, need: int, kind: str) -> None:
    """The data after the header holds ``need`` bytes (binary), or a compressed block of that size."""
    have = path.stat().st_size - header_bytes
    if kind == "binary":
        if have < need:
            raise InputFileError(path, f"truncated: the header declares {need} bytes of points but only {have} "
                                       "bytes follow it", data_line)
        return
    with open(path, "rb") as fh:
        fh.seek(header_bytes)
        sizes = fh.read(8)
    if len(sizes) < 8:
        raise InputFileError(path, "truncated: no compressed block sizes after the header", data_line)
    compressed, uncompressed = struct.unpack("<II", sizes)
    if uncompressed != need:
        raise InputFileError(path, f"the compressed block decompresses to {uncompressed} bytes, but the points "
                                   f"need {need}", data_line)
    if compressed > have - 8:
        raise InputFileError(path, f"truncated: the compressed block has {compressed} bytes, only {have - 8} "
                                   "follow", data_line)


def _check_ascii(path: Path, header_bytes: int, header_lines: int, n: int, width: int, names: list[str],
                 counts: list[int]) -> None:
    """Exactly ``n`` rows after the header, each with ``width`` numbers, and finite x, y, z."""
    body = path.read_bytes()[header_bytes:]
    try:
        values, row_counts, rows = parse_ragged(body, path)
    except InputFileError as exc:  # its line counts from the end of the header
        raise InputFileError(path, exc.message, header_lines + (exc.line or 0)) from None
    if len(row_counts) != n:
        last = header_lines + (int(rows[min(n, len(rows) - 1)]) if len(rows) else 0)  # the first extra row
        raise InputFileError(path, f"the header declares {n} points, found {len(row_counts)} rows"
                                   + (" (truncated?)" if len(row_counts) < n else ""), last)
    bad = np.flatnonzero(row_counts != width)
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, f"expected {width} values per point, found {row_counts[k]}",
                             header_lines + int(rows[k]))
    if n:
        refuse_cut_tail(body, path, header_lines + int(rows[-1]))
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    columns = [int(offsets[names.index(axis)]) for axis in ("x", "y", "z")]
    xyz = values.reshape(n, width)[:, columns] if n else np.zeros((0, 3))
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InputFileError(path, "non-finite point coordinate (NaN or inf)", header_lines + int(rows[k]))
