"""A loaded session: config, camera, marker layout, frames and ground truth, all validated."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.camera import CameraModel, load_camera
from workbench.caltag.layout import Layout
from workbench.caltag.matfile import load_marker
from workbench.errors import UserError
from workbench.sessions.config import SessionConfig, load_session_config
from workbench.sessions.frames import FrameSource, image_source, video_source
from workbench.sessions.truth import TruthRow, load_ground_truth


@dataclass
class Session:
    """Everything a run needs; ``truth`` maps frame index -> config label and true values."""

    config: SessionConfig
    camera: CameraModel
    layout: Layout
    frames: FrameSource
    truth: dict[int, TruthRow]

    @property
    def folder(self) -> Path:
        return self.config.folder

    def reference_index(self) -> int | None:
        """Frame index named by ``reference_frame`` (an index or a frame name), or None."""
        ref = self.config.reference_frame.strip()
        if not ref:
            return None
        if ref in self.frames.names:
            return self.frames.names.index(ref)
        if ref.isdigit() and int(ref) < len(self.frames):
            return int(ref)
        raise UserError(f"{self.folder / 'session.toml'}: reference_frame {ref!r} is neither a frame "
                        f"name nor an index below {len(self.frames)}")


def load_session(folder: str | Path, check_size: bool = True) -> Session:
    """Load and validate a session folder; refuses (UserError) rather than produce wrong numbers.

    With ``check_size`` the first frame is read and its size compared to the camera's.
    """
    cfg = load_session_config(folder)
    if cfg.rig:
        raise UserError(f"{cfg.folder / 'session.toml'}: a rig session (rig = {cfg.rig!r}); run it with "
                        "`workbench run` or in the Joints tab (docs/rig.md)")
    for key, path in (("camera", cfg.camera_path), ("marker", cfg.marker_path)):
        if not path.exists():
            raise UserError(f"{path}: no such {key} file; fix {key} = ... in {cfg.folder / 'session.toml'} "
                            f"or copy the {key} file there")
    camera = load_camera(cfg.camera_path)
    layout = load_marker(cfg.marker_path)
    if cfg.video:
        frames = video_source(cfg.path(cfg.video), cfg.frame_rate_hz)
    else:
        frames = image_source(cfg.folder, cfg.images, cfg.frame_rate_hz)
    truth = load_ground_truth(cfg.truth_path, frames.names) if cfg.truth_path.is_file() else {}
    session = Session(cfg, camera, layout, frames, truth)
    session.reference_index()
    if check_size:
        check_frame_size(frames.read(0), camera, frames.names[0], cfg.camera_path)
    return session


def check_frame_size(image, camera: CameraModel, name: str, camera_path) -> None:
    h, w = image.shape[:2]
    if (w, h) != camera.size:
        raise UserError(f"{name}: image is {w} x {h} px but {camera_path} is for {camera.width} x "
                        f"{camera.height}; use the camera file calibrated for these frames")


def new_session(folder: str | Path, camera_file: str | Path, marker_file: str | Path, *, images: str = "",
                video: str = "", force: bool = False, truth_template: bool = True, **meta) -> Path:
    """Create a session folder: validated copies of the camera (``camera.yaml``) and the marker
    layout (``marker.json``; a ``.mat`` pattern is converted) and a ``session.toml``.

    ``meta``: name, site, machine, operator, notes, frame_rate_hz, reference_frame, acceptance
    (the ``[acceptance]`` table). With ``truth_template`` a ``ground_truth.csv`` template is written
    when there is none (the caller about to write its own file passes False).
    Refuses to replace an existing ``session.toml`` unless ``force``.
    """
    from workbench.camera import save_camera
    from workbench.caltag.layout import save_layout
    from workbench.fileio import check_overwrite, creating_folder
    from workbench.sessions.config import SESSION_FILE, new_session_config, save_session_config

    folder = Path(folder)
    check_overwrite(folder / SESSION_FILE, force)
    camera = load_camera(camera_file)
    layout = load_marker(marker_file)
    with creating_folder(folder):  # a failed write leaves no half session
        save_camera(camera, folder / "camera.yaml", force=True)
        save_layout(layout, folder / "marker.json", force=True)
        cfg = new_session_config(folder, images=images, video=video,
                                 **{k: v for k, v in meta.items() if v is not None})
        path = save_session_config(cfg, force=force)
        if truth_template and not cfg.truth_path.exists():  # a template to fill in (or `capture --config` appends to)
            from workbench.fileio import write_text_atomic
            from workbench.sessions.truth import TEMPLATE
            write_text_atomic(cfg.truth_path, TEMPLATE)
        return path
