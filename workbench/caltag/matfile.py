"""Import and export of the original CALTag generator's ``.mat`` pattern files.

The original stores ``CODE`` and ``ID`` with the top printed row first; our
layouts keep row 0 at the bottom (board frame), so rows are flipped here and
only here. ``scale`` is the square size in the unit the user printed with
(inches by default in the original), so import needs either the square size
in mm or that unit.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from workbench.caltag.codes import CodeSpec, code_set
from workbench.caltag.layout import Layout, check_grid, load_layout
from workbench.caltag.mat5 import check_mat5
from workbench.errors import UserError
from workbench.fileio import atomic_output

MM_PER_UNIT = {"in": 25.4, "cm": 10.0, "mm": 1.0}
REQUIRED_FIELDS = ("CODE", "ID", "layout", "idBits", "crcBits", "minHamming")
LAYOUT_NUMBERS = {1: "checker", 2: "rotated"}


def _scalar(mat: dict, name: str, path: Path) -> float:
    value = np.asarray(mat[name])
    if value.size != 1 or not np.issubdtype(value.dtype, np.number):
        raise UserError(f"{path}: field {name!r} must be a number; is this an original CALTag pattern file?")
    number = float(value.ravel()[0])
    if not np.isfinite(number):
        fix = "give the printed square size with --square-mm" if name == "scale" else \
            "is this an original CALTag pattern file?"
        raise UserError(f"{path}: field {name!r} is {number}, not a finite number; {fix}")
    return number


def import_mat(path: str | Path, *, square_mm: float | None = None, scale_unit: str | None = None) -> Layout:
    """Read an original pattern file as a :class:`Layout`.

    Give ``square_mm`` (the printed square size) or ``scale_unit`` (``in``,
    ``cm``: the unit of the file's ``scale`` field, so that
    ``square_mm = scale * unit``).
    """
    import scipy.io  # here, not at module import: it costs 0.3 s of CPU (`workbench marker info`)

    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"{path}: no such file")
    except OSError as exc:
        raise UserError(f"{path}: cannot read the file ({exc.strerror or exc}); check the path and its permissions")
    check_mat5(path, data)  # scipy crashes the process on some damaged files
    try:
        import scipy.io  # here, not at module level: scipy.io costs 0.2 s of every CLI start
        mat = scipy.io.loadmat(io.BytesIO(data))
    except Exception as exc:  # noqa: BLE001  (scipy raises several types for non-MAT input)
        raise UserError(f"{path}: not a MATLAB .mat file ({exc.__class__.__name__}); "
                        "pass a pattern file written by the original CALTag generator")
    missing = [f for f in REQUIRED_FIELDS if f not in mat]
    if missing:
        raise UserError(f"{path}: missing field(s) {', '.join(missing)}; not an original CALTag pattern file")
    kind_number = int(_scalar(mat, "layout", path))
    if kind_number not in LAYOUT_NUMBERS:
        raise UserError(f"{path}: layout {kind_number} is unknown (1 = checker, 2 = rotated)")
    id_bits, crc_bits = int(_scalar(mat, "idBits", path)), int(_scalar(mat, "crcBits", path))
    try:
        spec = CodeSpec(id_bits + crc_bits, crc_bits, int(_scalar(mat, "minHamming", path)))
    except UserError as exc:
        raise UserError(f"{path}: {exc}; is this an original CALTag pattern file?") from None
    for name in ("ID", "CODE"):
        if not np.issubdtype(np.asarray(mat[name]).dtype, np.number):
            raise UserError(f"{path}: field {name!r} must be a matrix of numbers; is this an original CALTag "
                            "pattern file?")
    ids = np.asarray(mat["ID"], dtype=np.int64)[::-1].copy()
    codes = np.asarray(mat["CODE"], dtype=np.int64)[::-1].copy()
    if ids.ndim != 2 or ids.shape != codes.shape or ids.size == 0:
        raise UserError(f"{path}: ID and CODE must be matrices of the same size")
    square_mm = _square_mm(mat, path, square_mm, scale_unit)
    try:
        check_grid(ids.shape[0], ids.shape[1], square_mm, LAYOUT_NUMBERS[kind_number])
    except UserError as exc:
        raise UserError(f"{path}: {exc}; give the printed size with --square-mm") from None
    known = dict(zip(code_set(spec).ids.tolist(), code_set(spec).codes.tolist()))
    bad = [i for i, c in zip(ids.ravel().tolist(), codes.ravel().tolist()) if known.get(i) != c]
    if bad:
        raise UserError(f"{path}: IDs {bad[:5]} do not match their codes in the {spec.bits}-bit code set")
    first = int(np.searchsorted(code_set(spec).ids, ids.min()))
    return Layout(LAYOUT_NUMBERS[kind_number], ids.shape[0], ids.shape[1], square_mm, spec, first, ids, codes)


def _square_mm(mat: dict, path: Path, square_mm: float | None, scale_unit: str | None) -> float:
    if square_mm is not None:
        if not (np.isfinite(square_mm) and square_mm > 0):
            raise UserError(f"--square-mm must be positive (got {square_mm})")
        return float(square_mm)
    if scale_unit is None:
        raise UserError(f"{path}: give the printed square size with --square-mm S, or --scale-unit in|cm "
                        "to read it from the file's scale field")
    if scale_unit not in MM_PER_UNIT:
        raise UserError(f"--scale-unit must be one of {', '.join(MM_PER_UNIT)} (got {scale_unit!r})")
    if "scale" not in mat:
        raise UserError(f"{path}: has no scale field; pass --square-mm instead")
    return _scalar(mat, "scale", path) * MM_PER_UNIT[scale_unit]


def layout_to_mat_dict(layout: Layout, scale_unit: str = "in") -> dict:
    """The fields the original generator writes, for ``layout``."""
    return {
        "scale": np.array([[layout.square_mm / MM_PER_UNIT[scale_unit]]]),
        "CODE": layout.codes[::-1].astype(float),
        "ID": layout.ids[::-1].astype(float),
        "layout": np.array([[1 if layout.kind == "checker" else 2]], dtype=np.uint8),
        "crcBits": np.array([[layout.spec.crc_bits]], dtype=np.uint8),
        "idBits": np.array([[layout.spec.id_bits]], dtype=np.uint8),
        "minHamming": np.array([[layout.spec.min_hamming]], dtype=np.uint8),
        "resCode": np.array([[layout.spec.side, layout.spec.side]], dtype=float),
        "resMarker": np.array([[8.0, 8.0]]),
        "resPattern": np.array([[layout.rows, layout.cols]], dtype=float),
    }


def export_mat(layout: Layout, path: str | Path, *, scale_unit: str = "in", force: bool = False) -> Path:
    """Write ``layout`` as an original-format pattern file (atomically)."""
    import scipy.io

    with atomic_output(path, force) as tmp:
        import scipy.io
        scipy.io.savemat(tmp, layout_to_mat_dict(layout, scale_unit), format="5")
    return Path(path)


def load_marker(path: str | Path, square_mm: float | None = None, scale_unit: str | None = None) -> Layout:
    """A layout from a ``.json`` layout file or an original ``.mat`` pattern file
    (``square_mm`` / ``scale_unit`` as :func:`import_mat`; ignored for ``.json``)."""
    path = Path(path)
    if path.suffix.lower() == ".mat":
        return import_mat(path, square_mm=square_mm, scale_unit=scale_unit)
    return load_layout(path)
