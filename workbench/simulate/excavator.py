"""The excavator twin: a stylised boom / stick / bucket chain on a cab, with a marker on each
link, seen from a tripod or from a camera on the cab; frames with known joint angles,
self-occlusion included.

Geometry of a 13 t class machine (boom 4.65 m, stick 2.5 m, bucket tip radius 1.16 m), in
the cab frame (mm): origin on the ground under the slew centre, x forward, y left, z up. Each
link is a flat plate parallel to the x-z plane at its own side offset toward the camera (the
camera stands on the right, -y, side): cab side (house) y = -1250, bucket side plate -520,
boom -250, stick -190 - so the house hides what passes behind it, the boom hides the stick
folded under it and a curled bucket hides the stick's end. At zero angle every link lies
along +x (rig convention, :mod:`workbench.rig.model`); the hinges turn about -y, so a positive
angle lifts the link.

:func:`twin` gives the **true** rig (exact mounts and hinges, what the renderer uses; its calibration record says
"exact", with zero covariance) and the
**as-measured** rig a site engineer would write down (mounts by tape measure: about 1° and
5 mm off; hinge points 3 mm and axes 0.3° off the drawings), which mount calibration then
corrects. The cab marker's mount is exact: it defines the cab frame.

``twin("cab")`` is the same machine seen by a camera fixed on the cab (:data:`CAB_CAMERA_EYE_MM`:
on a bracket at the house's right rear roof corner, 400 mm out from the side, looking forward
and down at the working area), which slews with the cab. A camera there sees the links' side
faces edge-on, so its markers stand on brackets :data:`BRACKET_MM` proud of the faces, turned
toward the cab (:data:`CAB_VIEW_FACING_DEG`); there is no cab marker - the camera's mount
(exact, like the cab marker's: it defines the cab frame) places the cab.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.camera import CameraModel, from_values
from workbench.caltag.layout import Layout, create_layout
from workbench.rig.chain import prior_parameters
from workbench.errors import UserError
from workbench.rig.model import CameraMount, Joint, Mount, Rig, RigCalibration, RigMarker, Tip
from workbench.rig.transforms import apply, axis_rotation, invert, rotation, transform
from workbench.simulate.layers import LayeredRender, Sheet, plate_sheet, render_sheets
from workbench.simulate.options import SceneOptions
from workbench.simulate.sheets import caltag_sheet

JOINTS = ("boom", "stick", "bucket")
LINKS = ("cab",) + JOINTS
MARKER_SQUARE_MM = 45.6  # the paper's 228 mm 4 x 4 marker
#: Side face (y, mm) of each link plate and its grey (0 ink .. 1 paper).
FACE_Y_MM = {"cab": -1250.0, "boom": -250.0, "stick": -190.0, "bucket": -520.0}
PLATE_GREY = {"cab": 0.50, "boom": 0.62, "stick": 0.56, "bucket": 0.42}
#: Plate boxes (x0, z0, x1, z1) in each link's frame at zero angle, mm.
PLATE_BOX_MM = {"cab": (-2700.0, 900.0, 300.0, 2700.0), "boom": (300.0, 1450.0, 5550.0, 1950.0),
                "stick": (4900.0, 1510.0, 8000.0, 1890.0), "bucket": (7450.0, 1100.0, 9050.0, 1950.0)}
BOOM_FOOT_MM = np.array([600.0, 0.0, 1700.0])
BOOM_MM, STICK_MM = 4650.0, 2500.0
TIP_MM = np.array([600.0 + BOOM_MM + STICK_MM + 1150.0, 0.0, 1700.0 - 150.0])
#: Marker centres (x, z) on each link's face at zero angle and their in-plane turn (deg).
MARKER_AT_MM = {"cab": (-650.0, 1850.0, 3.0), "boom": (2700.0, 1700.0, -7.0),
                "stick": (6550.0, 1700.0, 11.0), "bucket": (8050.0, 1500.0, -4.0)}
MARKER_TILT_DEG = {"cab": (0.0, 0.0), "boom": (0.8, -0.5), "stick": (-0.6, 0.9), "bucket": (0.5, 0.4)}
STANDOFF_MM = 3.0  # marker plate in front of the link face
RANGE_DEG = {"boom": (-20.0, 55.0), "stick": (-155.0, -40.0), "bucket": (-160.0, 25.0)}
#: As measured: hinge point errors (mm, x and z) and axis tilts (deg), mount errors (deg, mm).
HINGE_ERROR = {"boom": (2.0, -3.0, 0.2), "stick": (-3.0, 2.0, -0.3), "bucket": (2.5, 1.5, 0.25)}
MOUNT_ERROR = {"boom": ((0.8, -0.6, 1.1), (4.0, -3.0, 5.0)), "stick": ((-1.0, 0.7, -0.9), (-5.0, 4.0, 3.0)),
               "bucket": ((0.6, 1.0, -1.2), (3.0, 5.0, -4.0))}
#: The cab camera: eye and the point it looks at, cab frame (mm).
CAB_CAMERA_EYE_MM = np.array([-800.0, -1650.0, 3100.0])
CAB_CAMERA_TARGET_MM = np.array([4500.0, -250.0, 1800.0])
#: Cab view: markers on brackets this far proud of the link faces (toward -y), turned toward the cab
#: camera by (turn about the link's z at zero angle, tilt up out of the horizontal), deg - the turns
#: that keep each marker within 60° of facing the camera over most of the twin's trajectory.
BRACKET_MM = 200.0
CAB_VIEW_FACING_DEG = {"boom": (80.0, 60.0), "stick": (40.0, -60.0), "bucket": (0.0, -60.0)}
CAMERA_MOUNTS = ("tripod", "cab")


def site_camera() -> CameraModel:
    """A 5 MP site camera (2592 x 1944 px, 2.2 µm pixels, 5.3 mm lens: fx = fy = 2400 px, 57° x 44°
    field of view, mild barrel distortion): the manipulator's working area in view from 8 m,
    the 228 mm markers' squares 13-14 px wide there."""
    return from_values(2400.0, 2400.0, 1295.5, 971.5, 2592, 1944, k1=-0.06, k2=0.04,
                       target="simulated 5 MP site camera, 5.3 mm lens (excavator twin)")


def twin_layouts() -> dict[str, Layout]:
    """One 228 mm 4 x 4 marker per link, code-set offsets 0, 16, 32, 48 (no shared IDs)."""
    return {link: create_layout(4, 4, MARKER_SQUARE_MM, offset=16 * i) for i, link in enumerate(LINKS)}


def _face_rotation() -> np.ndarray:
    """Board -> link rotation of a sheet on a side face: board x along link x, board y up (z),
    board z out of the face toward the camera (-y)."""
    return np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _true_mount(link: str, layout: Layout) -> Mount:
    x, z, turn = MARKER_AT_MM[link]
    tx, ty = MARKER_TILT_DEG[link]
    R = _face_rotation() @ rotation(np.radians([tx, ty, turn]))
    centre = np.array([*layout.centre_mm(), 0.0])
    pos = np.array([x, FACE_Y_MM[link] - STANDOFF_MM, z])
    return Mount(R, pos - R @ centre)


def _bracket_mount(link: str, layout: Layout) -> Mount:
    """A cab-view marker: on a bracket, its face's normal turned toward the cab camera."""
    x, z, turn = MARKER_AT_MM[link]
    beta, tilt = np.radians(CAB_VIEW_FACING_DEG[link])
    normal = np.array([-np.sin(beta) * np.cos(tilt), -np.cos(beta) * np.cos(tilt), np.sin(tilt)])
    bx = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    bx /= np.linalg.norm(bx)
    R = np.column_stack([bx, np.cross(normal, bx), normal]) @ rotation(np.radians([0.0, 0.0, turn]))
    centre = np.array([*layout.centre_mm(), 0.0])
    return Mount(R, np.array([x, FACE_Y_MM[link] - BRACKET_MM, z]) - R @ centre)


def cab_camera_mount() -> CameraMount:
    """The cab camera's mount on the cab (exact): ``X_cab = R X_cam + t``."""
    T_cam_cab = look_at(CAB_CAMERA_EYE_MM, CAB_CAMERA_TARGET_MM)
    return CameraMount("cab", Mount(T_cam_cab[:3, :3].T, CAB_CAMERA_EYE_MM.copy(), 0.0, 0.0))


def _true_joints() -> list[Joint]:
    pins = {"boom": BOOM_FOOT_MM, "stick": BOOM_FOOT_MM + [BOOM_MM, 0, 0],
            "bucket": BOOM_FOOT_MM + [BOOM_MM + STICK_MM, 0, 0]}
    parents = {"boom": "cab", "stick": "boom", "bucket": "stick"}
    return [Joint(j, parents[j], j, pins[j].astype(float), np.array([0.0, -1.0, 0.0]), RANGE_DEG[j]) for j in JOINTS]


def twin(camera_mount: str = "tripod", layout_files: dict[str, str] | None = None) -> tuple[Rig, Rig]:
    """``(true rig, as-measured rig)`` of the twin (module doc) for a camera on a ``"tripod"``
    or on the ``"cab"``; markers named after their links, layout files named
    ``markers/<link>.json`` unless ``layout_files`` says otherwise."""
    if camera_mount not in CAMERA_MOUNTS:
        raise UserError(f"--camera {camera_mount}: choose from {', '.join(CAMERA_MOUNTS)}")
    layouts = twin_layouts()
    files = layout_files or {k: f"markers/{k}.json" for k in LINKS}
    on_cab = camera_mount == "cab"
    place = _bracket_mount if on_cab else _true_mount
    true_markers = tuple(RigMarker(k, k, layouts[k], files[k], place(k, layouts[k]))
                         for k in (JOINTS if on_cab else LINKS))
    joints = _true_joints()
    tip = Tip("bucket", TIP_MM.copy())
    true = Rig("excavator-twin", true_markers, tuple(joints), tip, camera=cab_camera_mount() if on_cab else None)
    names = prior_parameters(true)[0].names
    true = true.with_mounts({}, calibration=RigCalibration("the twin's truth", "", 0, 0.0, names,
                                                           np.zeros((len(names), len(names))), "exact"))
    measured_markers = []
    for m in true_markers:
        mount = true.mount_of(m.name)
        if m.link == "cab":
            measured_markers.append(RigMarker(m.name, m.link, m.layout, m.layout_file,
                                              Mount(mount.R, mount.t_mm, 0.0, 0.0)))
            continue
        d_rot, d_t = MOUNT_ERROR[m.link]
        R = rotation(np.radians(d_rot)) @ mount.R
        measured_markers.append(RigMarker(m.name, m.link, m.layout, m.layout_file,
                                          Mount(R, mount.t_mm + d_t, 1.5, 8.0)))
    measured_joints = []
    for j in joints:
        dx, dz, tilt = HINGE_ERROR[j.name]
        axis = axis_rotation([1.0, 0.0, 0.0], np.radians(tilt)) @ j.axis
        measured_joints.append(Joint(j.name, j.parent, j.child, j.point_mm + [dx, 0.0, dz], axis, j.range_deg))
    measured = Rig("excavator-twin", tuple(measured_markers), tuple(measured_joints), tip, camera=true.camera)
    return true, measured


# ---- motion and camera ------------------------------------------------------------------
def joint_trajectory(n_frames: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(angles_deg (n, 3) boom/stick/bucket, slew_deg (n,))``: a smooth working cycle through
    the joints' ranges (phases from ``seed``), with poses where links hide one another."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_frames, endpoint=False)
    ph = rng.uniform(0, 2 * np.pi, 4)
    out = np.empty((n_frames, 3))
    for k, (j, cycles) in enumerate(zip(JOINTS, (1, 2, 3))):
        lo, hi = RANGE_DEG[j]
        mid, half = (lo + hi) / 2, 0.47 * (hi - lo)
        out[:, k] = mid + half * np.sin(2 * np.pi * cycles * s + ph[k])
    return out, 4.0 * np.sin(2 * np.pi * s + ph[3])


def tripod_view(distance_mm: float, height_mm: float = 1600.0) -> np.ndarray:
    """``T_cam_world``: a tripod ``distance_mm`` to the right of the boom's face (camera on -y),
    level, looking at the middle of the working area (x 3.0 m, z 3.0 m)."""
    eye = np.array([3000.0, FACE_Y_MM["boom"] - float(distance_mm), float(height_mm)])
    return look_at(eye, np.array([3000.0, FACE_Y_MM["boom"], 3000.0]))


def cab_camera_view(slew_deg: float) -> np.ndarray:
    """``T_cam_world`` of the cab camera with the cab slewed by ``slew_deg`` (it slews along)."""
    return cab_camera_mount().T_cam_link @ invert(cab_in_world(slew_deg))


def look_at(eye, target) -> np.ndarray:
    """``T_cam_frame`` of a camera at ``eye`` looking at ``target`` (both mm in that frame), its
    image rows level (x right, y down, z forward; the frame's z up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.vstack([right, down, forward])
    return transform(R, -R @ eye)


def cab_in_world(slew_deg: float) -> np.ndarray:
    """``T_world_cab``: the cab slewed by ``slew_deg`` about the vertical through its centre."""
    return transform(axis_rotation([0.0, 0.0, 1.0], np.radians(slew_deg)), np.zeros(3))


# ---- one frame --------------------------------------------------------------------------
@dataclass(frozen=True)
class TwinFrame:
    """A rendered frame of the twin and its truth: joint angles (deg), the tip in the cab frame,
    ``T_cam_cab`` and, per marker, its true pose in the camera and which saddle points are seen."""

    render: LayeredRender
    angles_deg: dict[str, float]
    tip_mm: np.ndarray
    T_cam_cab: np.ndarray
    marker_poses: dict[str, np.ndarray]
    n_visible: dict[str, int]


def render_twin(rig: Rig, camera: CameraModel, T_cam_world: np.ndarray, angles_deg: dict[str, float],
                slew_deg: float, options: SceneOptions, seed: int) -> TwinFrame:
    """Render the true ``rig`` (from :func:`twin`) at the given joint angles and slew: link plates
    and markers as sheets, nearest in front (:func:`workbench.simulate.layers.render_sheets`)."""
    T_cam_cab = T_cam_world @ cab_in_world(slew_deg)
    links = rig.link_transforms({j: np.radians(a) for j, a in angles_deg.items()})
    sheets, poses = [], {}
    face = _face_rotation()
    for link in LINKS:
        x0, z0, x1, z1 = PLATE_BOX_MM[link]
        T_link_plate = transform(face, [0.0, FACE_Y_MM[link], 0.0])
        T = T_cam_cab @ links[link] @ T_link_plate
        sheets.append(Sheet(plate_sheet(x1 - x0, z1 - z0, PLATE_GREY[link], (x0, z0)), T[:3, :3], T[:3, 3]))
    for m in rig.markers:
        T = T_cam_cab @ links[m.link] @ rig.mount_of(m.name).T
        poses[m.name] = T
        sheets.append(Sheet(caltag_sheet(m.layout, options), T[:3, :3], T[:3, 3], m.layout.points_mm()))
    render = render_sheets(sheets, camera, options, seed)
    n_visible = {m.name: int(v.sum()) for m, v in zip(rig.markers, render.visible[len(LINKS):])}
    tip = rig.tip_position({j: np.radians(a) for j, a in angles_deg.items()})
    return TwinFrame(render, dict(angles_deg), tip, T_cam_cab, poses, n_visible)


def marker_depth_mm(frame: TwinFrame, rig: Rig, name: str) -> float:
    """Camera-frame depth of a marker's centre in a twin frame, mm."""
    m = rig.marker(name)
    return float(apply(frame.marker_poses[name], [[*m.layout.centre_mm(), 0.0]])[0, 2])




