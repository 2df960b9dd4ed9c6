"""Synthetic rig sessions: the excavator twin driven through a joint trajectory, rendered into
a session folder that ``workbench run`` and ``workbench rig calibrate`` read.

The folder (docs/rig.md): ``session.toml`` (with ``rig = "rig.toml"``), ``rig.toml`` (the
*as-measured* rig of :func:`workbench.simulate.excavator.twin`: mounts and hinges a few mm and
tenths of a degree off, to be calibrated), ``markers/<link>.json``, ``camera.yaml``,
``frames/NNNNN_<station>.png`` and ``ground_truth.csv`` with the true joint angles and tip of
every frame. Stations are tripod positions (``d08`` = 8 m to the boom's side face, ``d11``,
``d15``); each renders the whole trajectory. Frame ``k`` of station ``s`` uses noise seed
``seed + 1000 s + k`` and the trajectory's phases come from ``seed``, so a calibration session
and a test session of different seeds see different motions. With ``camera_mount="cab"`` the
camera is fixed on the cab (:func:`workbench.simulate.excavator.twin`): one station ``cab``, the
rig file has a ``[camera]`` table and no cab marker. Rendering runs on every core.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from workbench.camera import CameraModel, save_camera
from workbench.caltag.layout import save_layout
from workbench.errors import UserError
from workbench.fileio import atomic_output, check_overwrite, write_text_atomic
from workbench.parallel import imap_ordered
from workbench.rig.model import Rig
from workbench.rig.rigfile import save_rig
from workbench.rig.truth import JointTruth, write_joint_truth
from workbench.sessions.config import SESSION_FILE, dumps_toml, new_session_config
from workbench.simulate.excavator import (JOINTS, cab_camera_view, joint_trajectory, render_twin, site_camera,
                                          tripod_view, twin)
from workbench.simulate.options import SceneOptions
from workbench.simulate.presets import SESSION_OPTIONS

RIG_FILE = "rig.toml"
STATIONS_MM = {"d08": 8000.0, "d11": 11000.0, "d15": 15000.0}
CAB_STATION = "cab"  # the one "station" of a camera on the cab
RIG_PRESET = "excavator-rig"
VIDEO_FILE, VIDEO_FPS = "frames.avi", 30.0


@dataclass(frozen=True)
class RigSessionSpec:
    """A synthetic rig session: stations (name -> tripod distance, mm), frames per station, the
    camera, the scene options and where the camera is (``"tripod"`` or ``"cab"``). ``video``:
    the frames of one station as a video ``frames.avi`` (:data:`VIDEO_FPS`) instead of PNGs;
    ``cycle_frames``: the frames of a whole working cycle (:func:`~workbench.simulate.excavator.joint_trajectory`),
    of which the session holds the first ``frames_per_station`` (default: one whole cycle; a
    video of a cycle of 20 s at 30 frames/s takes 600)."""

    stations: dict[str, float]
    frames_per_station: int = 60
    camera: CameraModel | None = None
    options: SceneOptions = SESSION_OPTIONS
    camera_mount: str = "tripod"
    video: bool = False  # write the frames as one video (frames.avi, MJPG, VIDEO_FPS) instead of PNGs
    cycle_frames: int | None = None  # the working cycle spans this many frames (default: the session's)


def rig_preset(parts=None, frames: int | None = None, camera_mount: str = "tripod") -> RigSessionSpec:
    """The ``excavator-rig`` preset; ``parts``: stations among d08, d11, d15 (default d08) for a
    camera on a tripod; ``camera_mount="cab"``: the camera on the cab (no stations)."""
    n = 60 if frames is None else int(frames)
    if n < 1:
        raise UserError(f"--frames-per-config must be at least 1 (got {n})")
    if camera_mount == "cab":
        if parts:
            raise UserError("--parts names tripod stations; a camera on the cab has none (leave --parts out)")
        return RigSessionSpec({CAB_STATION: 0.0}, n, site_camera(), camera_mount="cab")
    if camera_mount != "tripod":
        raise UserError(f"--camera {camera_mount}: choose tripod or cab")
    names = list(parts) if parts else ["d08"]
    bad = [p for p in names if p not in STATIONS_MM]
    if bad:
        raise UserError(f"--parts: unknown station(s) {', '.join(bad)} for {RIG_PRESET}; choose from "
                        f"{','.join(STATIONS_MM)}")
    return RigSessionSpec({p: STATIONS_MM[p] for p in names}, n, site_camera())


@dataclass(frozen=True)
class _FrameJob:
    path: str
    rig: Rig
    camera: CameraModel
    T_cam_world: np.ndarray
    angles_deg: tuple[float, ...]
    slew_deg: float
    options: SceneOptions
    seed: int


def _render(job: _FrameJob) -> JointTruth:
    frame = render_twin(job.rig, job.camera, job.T_cam_world, dict(zip(JOINTS, job.angles_deg)), job.slew_deg,
                        job.options, job.seed)
    with atomic_output(job.path, force=True) as tmp:
        if not cv2.imwrite(str(tmp), frame.render.image):
            raise UserError(f"{job.path}: cannot write the frame")
    return JointTruth("", dict(frame.angles_deg), tuple(float(v) for v in frame.tip_mm))  # type: ignore[arg-type]


def simulate_rig_session(spec: RigSessionSpec, out: str | Path, *, seed: int = 0, force: bool = False,
                         workers: int | None = None,
                         progress: Callable[[int, int], None] | None = None) -> Path:
    """Render ``spec`` into the session folder ``out`` (module doc); refuses to write into an
    existing session unless ``force``. Returns the folder."""
    out = Path(out)
    if spec.video and len(spec.stations) != 1:
        raise UserError("a rig video session has one station (one camera position); give one station")
    check_overwrite(out / SESSION_FILE, force)
    camera = spec.camera or site_camera()
    true, measured = twin(spec.camera_mount)
    frames_dir = out / "frames"
    if frames_dir.is_dir() and force:
        for old in frames_dir.glob("*.png"):
            old.unlink()
    frames_dir.mkdir(parents=True, exist_ok=True)
    angles, slew = joint_trajectory(max(spec.cycle_frames or 0, spec.frames_per_station), seed)
    jobs: list[_FrameJob] = []
    labels: list[str] = []
    for s, (station, distance) in enumerate(spec.stations.items()):
        for k in range(spec.frames_per_station):
            path = frames_dir / f"{len(jobs):05d}_{station}.png"
            view = cab_camera_view(float(slew[k])) if spec.camera_mount == "cab" else tripod_view(distance)
            jobs.append(_FrameJob(str(path), true, camera, view, tuple(angles[k]), float(slew[k]), spec.options,
                                  seed + 1000 * s + k))
            labels.append(f"{station}_f{k:03d}")
    truths = list(imap_ordered(_render, jobs, workers=workers, progress=progress))
    if spec.video:
        _frames_to_video([Path(j.path) for j in jobs], out / VIDEO_FILE)
    measured = _with_folder(measured, out)
    for m in measured.markers:
        save_layout(m.layout, out / m.layout_file, force=True)
    save_rig(measured, out / RIG_FILE, force=True)
    save_camera(camera, out / "camera.yaml", force=True)
    write_joint_truth(out / "ground_truth.csv", [(lab, str(i), t) for i, (lab, t) in enumerate(zip(labels, truths))],
                      measured, force=True)
    _write_session_toml(out, spec, seed)  # last: a session exists only once complete
    return out


def _frames_to_video(paths: list[Path], out: Path) -> Path:
    """The rendered PNG frames written as one MJPG video (:data:`VIDEO_FPS`), the PNGs removed."""
    from workbench.sessions.frames import read_frame_file
    from workbench.simulate.video import write_video

    write_video((read_frame_file(p) for p in paths), out, VIDEO_FPS, force=True)
    for p in paths:
        p.unlink()
    if paths:
        with contextlib.suppress(OSError):
            paths[0].parent.rmdir()
    return out


def _with_folder(rig: Rig, folder: Path) -> Rig:
    from dataclasses import replace
    return replace(rig, folder=folder)


def _write_session_toml(out: Path, spec: RigSessionSpec, seed: int) -> Path:
    o = spec.options
    where = ("camera on the cab" if spec.camera_mount == "cab" else
             "stations " + ", ".join(f"{k} {v / 1000:g} m" for k, v in spec.stations.items()))
    cycle = f" of a working cycle of {spec.cycle_frames}" if spec.cycle_frames else ""
    notes = (f"synthetic: {RIG_PRESET} (excavator twin, docs/rig.md); {where}; {spec.frames_per_station} frames "
             f"each{cycle}{f', as a video at {VIDEO_FPS:g} frames/s' if spec.video else ''}; seed {seed}; noise blur_px {o.blur_px}, noise {o.noise}, jpeg {o.jpeg_quality}, supersample "
             f"{o.supersample}; rig.toml is the as-measured rig (calibrate it with `workbench rig calibrate`)")
    frames = {"video": VIDEO_FILE} if spec.video else {"images": "frames/*.png"}
    cfg = new_session_config(out, name=out.name, marker="", **frames, site="simulated",
                             machine="excavator twin (13 t class)", operator="workbench simulate", notes=notes,
                             rig=RIG_FILE)
    tables = cfg.to_tables()
    tables["acceptance"] = {"joint_deg": 0.5, "tip_mm": 30.0}
    tables["pose"] = {"robust": False, "refine": "off"}
    header = "# workbench rig session; paths are relative to this folder; see docs/rig.md\n"
    return write_text_atomic(out / SESSION_FILE, header + dumps_toml(tables), force=True)
