"""A new rig: one marker per link (layouts with distinct code-set offsets, printable PDFs) and a
rig file to complete on site (``workbench rig new``).

Geometry ``excavator-13t`` fills in the hinges, working ranges and tip of the 13 t class
machine of the twin (:mod:`workbench.simulate.excavator`) and the cab marker's mount on the
house side; ``none`` chains the links in order with placeholder hinges (axis -y through the
origin) to be measured, and the root marker's board frame is the machine frame (identity
mount: measure the hinges in it). Only the root marker gets a mount; the others are calibrated
(``workbench rig calibrate``) or measured into the file.

``camera_on_root``: the camera is fixed on the root link (a cab camera): no marker on that link,
a ``[camera]`` table instead - the twin's cab camera mount with ``excavator-13t``, else the
identity (the camera frame is the machine frame; measure the mount or the hinges in it).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from workbench.caltag.layout import create_layout
from workbench.errors import UserError
from workbench.fileio import check_overwrite
from workbench.printing import write_marker
from workbench.rig.model import CameraMount, Joint, Mount, Rig, RigMarker
from workbench.rig.rigfile import NAME_PATTERN, save_rig, with_reference_mount

GEOMETRIES = ("excavator-13t", "none")


def parse_links(text: str) -> list[str]:
    """Link names from ``"cab,boom,stick,bucket"`` (root first), each a plain identifier."""
    links = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in links if not NAME_PATTERN.match(s)]
    if len(links) < 2 or bad or len(set(links)) != len(links):
        raise UserError(f"--links must name two or more distinct links, root first, letters/digits/_/- only "
                        f"(got {text!r}), e.g. --links cab,boom,stick,bucket")
    return links


def new_rig(folder: str | Path, links: list[str], *, rows: int = 4, cols: int = 4, square_mm: float = 45.6,
            geometry: str = "none", page: str = "a4", camera_on_root: bool = False,
            force: bool = False) -> tuple[Path, list[Path]]:
    """Write ``FOLDER/rig.toml`` and ``FOLDER/markers/<link>.json|.pdf`` (module doc); refuses to
    overwrite any of them without ``force``. Returns (rig file, marker files)."""
    if geometry not in GEOMETRIES:
        raise UserError(f"--geometry must be one of {', '.join(GEOMETRIES)} (got {geometry!r})")
    folder = Path(folder)
    rig_path = check_overwrite(folder / "rig.toml", force)
    layouts = [create_layout(rows, cols, square_mm, offset=k * rows * cols) for k in range(len(links))]
    markers = [RigMarker(link, link, lay, f"markers/{link}.json") for link, lay in zip(links, layouts)]
    joints = [Joint(f"{p}-{c}" if geometry == "none" else c, p, c, np.zeros(3), np.array([0.0, -1.0, 0.0]))
              for p, c in zip(links[:-1], links[1:])]
    camera = CameraMount(links[0], Mount(np.eye(3), np.zeros(3), 0.0, 0.0)) if camera_on_root else None
    rig = Rig(folder.name or "rig", tuple(markers[1:] if camera_on_root else markers), tuple(joints), None, None,
              folder, camera)
    rig = with_reference_mount(rig)
    if geometry == "excavator-13t":
        rig = _excavator(rig, links)
    written = []
    for m in rig.markers:
        for suffix in (".json", ".pdf"):
            check_overwrite(folder / Path(m.layout_file).with_suffix(suffix), force)
    for m in rig.markers:
        pdf, json_path, _ = write_marker(m.layout, folder / Path(m.layout_file).with_suffix(""), page, force=force)
        written += [json_path, pdf]
    return save_rig(rig, rig_path, force), written


def _excavator(rig: Rig, links: list[str]) -> Rig:
    from workbench.simulate.excavator import LINKS, twin

    if links != list(LINKS):
        raise UserError(f"--geometry excavator-13t needs --links {','.join(LINKS)} (got {','.join(links)})")
    if rig.camera is not None:
        true, _ = twin("cab")
        return replace(rig, name="excavator-13t", joints=true.joints, tip=true.tip, camera=true.camera)
    true, _ = twin()
    cab = true.mount_of(links[0])
    markers = (replace(rig.markers[0], mount=Mount(cab.R, cab.t_mm)),) + rig.markers[1:]
    return replace(rig, name="excavator-13t", markers=markers, joints=true.joints, tip=true.tip)
