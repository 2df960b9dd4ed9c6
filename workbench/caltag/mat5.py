"""A structural check of a MATLAB 5 ``.mat`` file before :func:`scipy.io.loadmat` reads it.

scipy's reader trusts the sizes written in the file: a damaged pattern file (a flipped byte in a
data type, an array whose data is shorter than its dimensions say) crashes the process with a
segmentation fault or a heap corruption (scipy 1.17, found by ``benchmarks/bench_fuzz.py``), which
no ``except`` can catch. :func:`check_mat5` walks the file's elements (MATLAB's "MAT-File
Format", level 5) and refuses, with a :class:`~workbench.errors.UserError` naming the file, any
element that runs past its container, any unknown data type, and any numeric or text array
whose data size does not match its dimensions. Cells, structures, objects and sparse arrays are
refused too: a CALTag pattern file holds plain numeric arrays only.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from workbench.errors import UserError

_HEADER = 128
MI_INT8, MI_INT32, MI_UINT32, MI_MATRIX, MI_COMPRESSED = 1, 5, 6, 14, 15
#: bytes per item of the data types an array's data may be stored in
_ITEM_BYTES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
#: array classes allowed: char (4), double, single and the integer classes (6-15)
_PLAIN_CLASSES = {4, *range(6, 16)}
MAX_ITEMS = 10_000_000  # per array: far above any pattern, far below a memory problem
MAX_INFLATED = 64 << 20  # bytes a compressed element may inflate to


class _Bad(Exception):
    """Why the structure is damaged (turned into the UserError by :func:`check_mat5`)."""


def check_mat5(path: str | Path, data: bytes) -> None:
    """Raise :class:`UserError` naming ``path`` unless ``data`` (the file's bytes) is a
    well-formed level-5 MAT file of plain numeric or text arrays (module doc)."""
    if len(data) < _HEADER or data[126:128] not in (b"IM", b"MI"):
        raise UserError(f"{path}: not a MATLAB 5 .mat file (no MAT header); pass a pattern file written by the "
                        "original CALTag generator")
    endian = "<" if data[126:128] == b"IM" else ">"
    try:
        _walk_top(data, _HEADER, len(data), endian)
    except _Bad as exc:
        raise UserError(f"{path}: damaged .mat file ({exc}); pass a pattern file written by the original "
                        "CALTag generator") from None


def _tag(data: bytes, pos: int, end: int, endian: str) -> tuple[int, int, int, int]:
    """(type, size, start of the data, end of the element incl. padding) of the element at ``pos``."""
    if pos + 8 > end:
        raise _Bad(f"element at byte {pos} is cut off")
    first, second = struct.unpack_from(endian + "II", data, pos)
    if first >> 16:  # small data element: size and type in one word, data in the next four bytes
        size, kind = first >> 16, first & 0xFFFF
        if size > 4:
            raise _Bad(f"small element at byte {pos} claims {size} bytes")
        return kind, size, pos + 4, pos + 8
    kind, size = first, second
    stop = pos + 8 + size
    if stop > end:
        raise _Bad(f"element at byte {pos} claims {size} bytes, past the end of its container")
    padded = stop if kind == MI_COMPRESSED else pos + 8 + -(-size // 8) * 8
    return kind, size, pos + 8, min(padded, end)


def _walk_top(data: bytes, pos: int, end: int, endian: str) -> None:
    while pos < end:
        if end - pos < 8 and not any(data[pos:end]):  # trailing padding
            return
        kind, size, start, pos = _tag(data, pos, end, endian)
        if kind == MI_COMPRESSED:
            try:
                inflater = zlib.decompressobj()
                inner = inflater.decompress(data[start:start + size], MAX_INFLATED)
            except zlib.error as exc:
                raise _Bad(f"compressed element: {exc}") from None
            if inflater.unconsumed_tail:
                raise _Bad(f"a compressed element inflates past {MAX_INFLATED >> 20} MB")
            _walk_top(inner, 0, len(inner), endian)
        elif kind == MI_MATRIX:
            _check_matrix(data, start, start + size, endian)
        else:
            raise _Bad(f"top-level element of type {kind} (expected an array)")


def _check_matrix(data: bytes, pos: int, end: int, endian: str) -> None:
    if pos == end:  # an empty matrix element
        return
    kind, size, start, pos = _tag(data, pos, end, endian)
    if kind != MI_UINT32 or size != 8:
        raise _Bad("array flags missing")
    flags = struct.unpack_from(endian + "I", data, start)[0]
    array_class, is_complex = flags & 0xFF, bool(flags & 0x800)
    if array_class not in _PLAIN_CLASSES:
        raise _Bad(f"array of class {array_class} (cell, structure, object or sparse)")
    kind, size, start, pos = _tag(data, pos, end, endian)
    if kind != MI_INT32 or size % 4 or size < 8:
        raise _Bad("array dimensions missing")
    dims = struct.unpack_from(f"{endian}{size // 4}i", data, start)
    items = 1
    for d in dims:
        if d < 0:
            raise _Bad(f"negative array dimension {d}")
        items *= d
    if items > MAX_ITEMS:
        raise _Bad(f"array of {items} items")
    kind, _, _, pos = _tag(data, pos, end, endian)
    if kind != MI_INT8:
        raise _Bad("array name missing")
    for _part in range(2 if is_complex else 1):
        kind, size, _, pos = _tag(data, pos, end, endian)
        if kind not in _ITEM_BYTES:
            raise _Bad(f"unknown data type {kind}")
        if size != items * _ITEM_BYTES[kind]:
            raise _Bad(f"array data of {size} bytes for {'x'.join(map(str, dims))} items of {_ITEM_BYTES[kind]}")
