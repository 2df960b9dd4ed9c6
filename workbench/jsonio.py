"""The one JSON writer of the package: numpy to Python, tuples to lists, NaN and inf to null.

Every JSON file and JSON line workbench writes goes through :func:`dumps` (strict JSON:
``allow_nan=False``, so a NaN that slipped through is a bug, not an invalid file). numpy is not
imported here (``workbench --help`` must start fast): a numpy value can only exist once numpy is.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any


def jsonable(obj: Any) -> Any:
    """A JSON-able copy of ``obj``: numpy scalars and arrays to Python, tuples and sets to lists,
    non-finite floats to ``None``, dict keys to strings, paths to strings, objects with
    ``to_dict()`` through it."""
    np = sys.modules.get("numpy")
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if np is not None and isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    if np is not None and isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if hasattr(obj, "to_dict"):
        return jsonable(obj.to_dict())
    return obj


def dumps(obj: Any, indent: int | None = None) -> str:
    """Strict JSON text of :func:`jsonable` ``(obj)``."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike, obj: Any, force: bool = False, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON (with a final newline) atomically; no overwrite without ``force``."""
    from workbench.fileio import write_text_atomic

    return write_text_atomic(path, dumps(obj, indent) + "\n", force)
