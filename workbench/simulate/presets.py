"""Synthetic-session set-ups: built-in presets and TOML specs.

A set-up is a camera, a marker layout, scene options (noise) and a list of static
configurations (true pose each); every configuration is rendered ``frames_per_config``
times with independent noise. Poses put the board centre on the optical axis at
``depth_mm`` (plus an optional x/y offset) with Euler angles per
:mod:`workbench.pose.angles`.

Presets:

* ``paper-2021`` — the paper's camera and 228 mm 4 x 4 marker (45.6 mm squares); parts
  ``depth`` (12 depths 1963 -> 7558 mm at pitch 0 and 45 deg), ``pitch`` (0 -> 60 deg in 5 deg
  steps at 4000 mm) and ``range`` (2 -> 16 m in 1 m steps at pitch 0 and 45 deg).
* ``smoke`` — three configurations at 2-4 m for fast tests.

Noise defaults are the detector benchmark's (:data:`workbench.simulate.scene.BENCHMARK_OPTIONS`:
blur, sensor noise, JPEG, lighting, clutter) with finer anti-aliasing, :data:`SESSION_OPTIONS`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from workbench.camera import CameraModel, load_camera, paper_camera
from workbench.caltag.layout import Layout, create_layout
from workbench.caltag.matfile import load_marker
from workbench.errors import UserError
from workbench.sessions.truth import check_label
from workbench.simulate.options import BENCHMARK_OPTIONS, SceneOptions

#: Sessions render 16 x 16 samples per pixel: with the renderer's default 4 x 4, the coverage of
#: edges aligned with the pixel grid (a frontal board) is quantised to 1/4 px, which moves the
#: detected saddle points by ~0.12 px in the same way in every frame (a deterministic 2-3.5 deg
#: tilt error at 4-7.5 m that no real sensor, integrating over the pixel area, produces); with
#: 16 x 16 it is ~0.03 px. Blur, noise, JPEG, lighting and clutter stay the benchmark's.
SESSION_OPTIONS = BENCHMARK_OPTIONS.with_(supersample=16)
#: The smoke preset trades some of that for speed.
SMOKE_OPTIONS = BENCHMARK_OPTIONS.with_(supersample=8)

PAPER_DEPTHS_MM = tuple(int(round(d)) for d in np.linspace(1963, 7558, 12))
PAPER_PARTS = ("depth", "pitch", "range")
PRESET_NAMES = ("paper-2021", "smoke")


@dataclass(frozen=True)
class ConfigSpec:
    """One static configuration: label and true pose (deg, mm; board centre in camera frame)."""

    label: str
    depth_mm: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    x_mm: float = 0.0
    y_mm: float = 0.0


@dataclass
class SessionSpec:
    """A synthetic-session set-up (see module docstring)."""

    name: str
    camera: CameraModel
    layout: Layout
    configs: list[ConfigSpec]
    options: SceneOptions = SESSION_OPTIONS
    frames_per_config: int = 5
    notes: str = ""


def _cfg(part: str, depth_mm: float, pitch_deg: float) -> ConfigSpec:
    return ConfigSpec(f"{part}_d{int(round(depth_mm)):05d}_p{int(round(pitch_deg)):02d}", float(depth_mm),
                      float(pitch_deg))


def paper_configs(parts=PAPER_PARTS) -> list[ConfigSpec]:
    """The paper-2021 configurations of the chosen parts, in order depth, pitch, range."""
    unknown = [p for p in parts if p not in PAPER_PARTS]
    if unknown:
        raise UserError(f"--parts: unknown part(s) {', '.join(unknown)}; choose from {','.join(PAPER_PARTS)}")
    out = []
    if "depth" in parts:
        out += [_cfg("depth", d, p) for p in (0, 45) for d in PAPER_DEPTHS_MM]
    if "pitch" in parts:
        out += [_cfg("pitch", 4000, p) for p in range(0, 61, 5)]
    if "range" in parts:
        out += [_cfg("range", d, p) for p in (0, 45) for d in range(2000, 16001, 1000)]
    return out


def paper_layout() -> Layout:
    """The paper's 228 mm 4 x 4 CALTag (45.6 mm squares)."""
    return create_layout(4, 4, 45.6)


def preset(name: str, parts=None) -> SessionSpec:
    """A built-in set-up by name (``paper-2021`` or ``smoke``)."""
    if name == "paper-2021":
        return SessionSpec("paper-2021", paper_camera(), paper_layout(),
                           paper_configs(tuple(parts) if parts else PAPER_PARTS),
                           notes="Zhao, Hu & Tian 2021 experiments, rendered")
    if name == "smoke":
        if parts:
            raise UserError("--parts applies to the paper-2021 preset only")
        return SessionSpec("smoke", paper_camera(), paper_layout(),
                           [ConfigSpec("near_p00", 2000.0), ConfigSpec("mid_p30", 3000.0, 30.0),
                            ConfigSpec("far_y10", 4000.0, 0.0, 0.0, 10.0)], SMOKE_OPTIONS, frames_per_config=2,
                           notes="small set-up for tests")
    raise UserError(f"--preset {name!r} is unknown; choose paper-2021, smoke or excavator-rig, or pass --spec FILE.toml")


# ---- TOML specs -----------------------------------------------------------------------
_OPTION_FIELDS = {f.name for f in fields(SceneOptions)} - {"occluders"}
_CONFIG_FIELDS = {f.name for f in fields(ConfigSpec)}


def load_spec(path: str | Path) -> SessionSpec:
    """A set-up from a TOML file (format in docs/sessions.md, "Synthetic sessions")."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such spec file")
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: invalid TOML ({exc})")
    base = Path(path).parent
    cam = data.get("camera", "paper")
    camera = paper_camera() if cam == "paper" else load_camera(base / cam)
    marker = data.get("marker", {})
    if isinstance(marker, str):
        layout = load_marker(base / marker)
    elif isinstance(marker, dict):
        try:
            layout = create_layout(int(marker.get("rows", 4)), int(marker.get("cols", 4)),
                                   float(marker.get("square_mm", 45.6)), kind=marker.get("kind", "checker"))
        except (TypeError, ValueError):
            raise UserError(f"{path}: [marker] needs whole rows, cols and a number square_mm")
    else:
        raise UserError(f"{path}: marker must be a layout file name or a [marker] table")
    noise = data.get("noise", {})
    bad = [k for k in noise if k not in _OPTION_FIELDS]
    if bad:
        raise UserError(f"{path}: [noise] has unknown key(s) {', '.join(bad)}; allowed: "
                        f"{', '.join(sorted(_OPTION_FIELDS))}")
    options = SESSION_OPTIONS.with_(**noise)
    configs = []
    for i, c in enumerate(data.get("config", [])):
        bad = [k for k in c if k not in _CONFIG_FIELDS]
        if bad or "label" not in c or "depth_mm" not in c:
            raise UserError(f"{path}: [[config]] number {i + 1} needs label and depth_mm (and only "
                            f"{', '.join(sorted(_CONFIG_FIELDS))})")
        try:
            spec = ConfigSpec(str(c["label"]), *(float(c.get(k, 0.0)) for k in
                                                 ("depth_mm", "pitch_deg", "roll_deg", "yaw_deg", "x_mm", "y_mm")))
        except (TypeError, ValueError):
            raise UserError(f"{path}: [[config]] {c.get('label')!r} has a non-numeric value")
        if not (spec.depth_mm > 0 and all(math.isfinite(getattr(spec, k)) for k in _CONFIG_FIELDS - {"label"})):
            raise UserError(f"{path}: [[config]] {spec.label!r} needs a positive finite depth_mm")
        check_label(spec.label, f"{path}: [[config]] number {i + 1}")  # labels name frame files
        configs.append(spec)
    if not configs:
        raise UserError(f"{path}: no [[config]] tables; add at least one with label and depth_mm")
    labels = [c.label for c in configs]
    if len(set(labels)) != len(labels):
        raise UserError(f"{path}: [[config]] labels must be unique")
    fpc = data.get("frames_per_config", 5)
    if not isinstance(fpc, int) or fpc < 1:
        raise UserError(f"{path}: frames_per_config must be a whole number >= 1")
    return SessionSpec(str(data.get("name", path.stem)), camera, layout, configs, options, fpc,
                       str(data.get("notes", "")))
