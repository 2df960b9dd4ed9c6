"""The CALTag detector on the original's photo, on renders with known truth, and
on images without a marker."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.caltag.detect import DetectOptions, Detection, detect
from workbench.camera import from_values
from workbench.caltag.layout import create_layout
from workbench.caltag.matfile import import_mat
from workbench.errors import UserError
from workbench.simulate.occlusion import Occluder
from workbench.simulate.options import BENCHMARK_OPTIONS, SceneOptions
from workbench.simulate.scene import render_at

LAYOUT_228 = create_layout(4, 4, 45.6)


@pytest.fixture(scope="module")
def test1(caltag_ref):
    layout = import_mat(caltag_ref / "output.mat", scale_unit="in")
    image = cv2.imread(str(caltag_ref / "test1.png"), cv2.IMREAD_UNCHANGED)
    ref = np.loadtxt(caltag_ref / "test1_reference_points.csv", delimiter=",", skiprows=1)
    return layout, image, ref


def _distances(det: Detection, ref: np.ndarray) -> np.ndarray:
    found = {(int(r), int(c)): p for r, c, p in zip(det.rows, det.cols, det.image_px)}
    assert all((int(r), int(c)) in found for r, c in ref[:, :2]), "a reference point is missing"
    return np.array([np.hypot(*(found[(int(r), int(c))] - (x, y))) for r, c, x, y in ref])


def test_original_photo_matches_reference_points(test1):
    layout, image, ref = test1
    det = detect(image, layout)
    assert len(det) == 45
    d = _distances(det, ref)
    assert np.median(d) <= 0.10
    assert d.max() <= 0.30
    assert len(det.ids) == 32 and set(det.ids) == set(layout.ids.ravel().tolist())
    assert det.rotation == 0
    np.testing.assert_allclose(det.board_mm, layout.point_mm(det.rows, det.cols))
    assert det.residual_px < 0.5 and det.n_inliers == 45


def test_grey_colour_and_16_bit_inputs_agree(test1):
    layout, image, ref = test1
    base = detect(image, layout)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    deep = (grey.astype(np.uint16) * 16)  # a 12-bit camera in a 16-bit file
    for variant in (grey, deep, cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)):
        det = detect(variant, layout)
        assert len(det) == 45
        assert np.max(_distances(det, ref)) <= 0.30
        np.testing.assert_allclose(det.image_px, base.image_px, atol=0.02)


def test_json_object_has_the_issue_fields(test1):
    layout, image, _ = test1
    obj = detect(image, layout).to_json("photo.png")
    assert set(obj) == {"image", "ok", "points", "ids", "error", "mirrored"}
    assert obj["mirrored"] is False
    assert obj["ok"] is True and obj["error"] is None and len(obj["points"]) == 45
    p = obj["points"][0]
    assert set(p) == {"row", "col", "x", "y", "x_mm", "y_mm", "quality"}
    assert (p["row"], p["col"]) == (0, 0) and abs(p["x"] - 75.963) < 0.1 and abs(p["y"] - 636.652) < 0.1
    assert 0 < p["quality"] <= 1


def _errors(render, det):
    truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
    return np.array([np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(det.rows, det.cols, det.image_px)])


def test_render_points_are_subpixel_accurate():
    opts = SceneOptions(blur_px=0.6, noise=0.01, lighting=0.0, clutter=False, jpeg_quality=None, supersample=16)
    render = render_at(LAYOUT_228, 3000, pitch_deg=25, yaw_deg=-15, roll_deg=10, options=opts, seed=3)
    det = detect(render.image, LAYOUT_228)
    assert len(det) == 25
    err = _errors(render, det)
    assert np.sqrt(np.mean(err ** 2)) <= 0.05


def test_long_range_board_is_placed_jointly():
    """At 15 m a code dot is 1.2 px: single codes fail their check, the joint match reads the board."""
    render = render_at(LAYOUT_228, 15000, options=BENCHMARK_OPTIONS, seed=1)
    assert len(detect(render.image, LAYOUT_228, DetectOptions(joint=False))) == 0
    det = detect(render.image, LAYOUT_228)
    assert len(det) >= 13
    assert _errors(render, det).max() < 0.5


def test_occluded_board_keeps_visible_points_and_no_wrong_ones():
    bar = Occluder.bar((-20.0, 60.0), (250.0, 110.0), 45.0)
    render = render_at(LAYOUT_228, 4000, pitch_deg=20, options=BENCHMARK_OPTIONS.with_(occluders=(bar,)), seed=2)
    det = detect(render.image, LAYOUT_228)
    err = _errors(render, det)
    assert err.max() < 0.5
    visible = {(int(r), int(c)) for r, c, v in zip(render.rows, render.cols, render.visible) if v}
    found = set(zip(det.rows.tolist(), det.cols.tolist()))
    assert len(visible) < 25 and len(found & visible) >= 0.9 * len(visible)


def test_board_cut_by_the_image_border():
    render = render_at(LAYOUT_228, 3000, offset_mm=(-560.0, 0.0), options=BENCHMARK_OPTIONS, seed=4)
    det = detect(render.image, LAYOUT_228)
    visible = int(render.visible.sum())
    assert 5 <= visible < 25
    assert len(det) >= visible - 1 and _errors(render, det).max() < 0.5


def test_strong_lens_distortion_uses_local_homographies():
    """Barrel distortion bends the grid by ~0.7 px off any homography: still every point, accurately."""
    camera = from_values(800, 800, 640, 480, 1280, 960, k1=-0.35, k2=0.12)
    layout = create_layout(6, 8, 30.0)
    render = render_at(layout, 700, pitch_deg=20, offset_mm=(-300.0, -200.0), camera=camera,
                       options=BENCHMARK_OPTIONS, seed=3)
    det = detect(render.image, layout)
    assert det.residual_px > 0.3  # the grid really is not a homography
    assert len(det) == int(render.visible.sum()) == 63
    assert _errors(render, det).max() < 0.15


def _fake_scenes(n=20, seed=0):
    """Cheap marker-free scenes: clutter, text, plain checkerboards, dot grids."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        img = np.full((480, 640), int(rng.integers(90, 200)), np.uint8)
        for _ in range(30):
            c = tuple(int(v) for v in rng.integers(0, 640, 2))
            g = int(rng.integers(0, 255))
            kind = rng.integers(0, 4)
            if kind == 0:
                cv2.rectangle(img, c, (c[0] + int(rng.integers(5, 90)), c[1] + int(rng.integers(5, 90))), g, -1)
            elif kind == 1:
                cv2.putText(img, "AB12 XY-9", c, cv2.FONT_HERSHEY_SIMPLEX, float(rng.uniform(0.5, 3)), g, 2)
            elif kind == 2:
                cv2.circle(img, c, int(rng.integers(3, 40)), g, -1)
            else:
                cv2.line(img, c, tuple(int(v) for v in rng.integers(0, 640, 2)), g, int(rng.integers(1, 6)))
        if k % 2 == 0:  # a plain checkerboard, some with dot codes of the wrong kind
            sq = int(rng.integers(12, 40))
            yy, xx = np.mgrid[0:6 * sq, 0:7 * sq]
            board = (((yy // sq) + (xx // sq)) % 2 * 255).astype(np.uint8)
            if k % 4 == 0:
                dots = rng.random((6, 7, 4, 4)) < 0.5
                u, v = (yy % sq) * 8 // sq - 2, (xx % sq) * 8 // sq - 2
                inner = (u >= 0) & (u < 4) & (v >= 0) & (v < 4)
                bit = dots[yy // sq, xx // sq, np.clip(u, 0, 3), np.clip(v, 0, 3)]
                board = np.where(inner, bit * 255, board).astype(np.uint8)
            M = cv2.getRotationMatrix2D((3.5 * sq, 3 * sq), float(rng.uniform(-40, 40)), 1.0)
            warped = cv2.warpAffine(board, M, (7 * sq, 6 * sq), borderValue=128)
            y0, x0 = int(rng.integers(0, 480 - 6 * sq)), int(rng.integers(0, 640 - 7 * sq))
            img[y0:y0 + 6 * sq, x0:x0 + 7 * sq] = warped
        noisy = img.astype(float) + rng.normal(0, 3, img.shape)
        yield cv2.GaussianBlur(np.clip(noisy, 0, 255).astype(np.uint8), (0, 0), 0.8)


def test_no_detection_without_the_marker(shared):
    for img in _fake_scenes():
        assert len(detect(img, LAYOUT_228)) == 0
    # renders with the board far outside the view: clutter, text and shapes only
    for seed in range(4):
        render = render_at(LAYOUT_228, 5000, offset_mm=(5000.0, 0.0), options=BENCHMARK_OPTIONS, seed=seed)
        assert len(detect(render.image, LAYOUT_228)) == 0
    for path in sorted((shared / "reference" / "circles-ximea").glob("*.jpg"))[:8]:
        assert len(detect(cv2.imread(str(path)), LAYOUT_228)) == 0


def test_blank_image_gives_an_empty_detection():
    det = detect(np.zeros((100, 120), np.uint8), LAYOUT_228)
    assert not det.ok and len(det) == 0 and det.homography is None and det.rotation is None
    assert det.to_json("x.png")["points"] == []


ROTATED_6X4 = create_layout(6, 4, 30.0, kind="rotated")


@pytest.mark.parametrize("depth, pitch, yaw, seed", [(1200, 50, 10, 1), (2000, 30, -20, 2), (3000, 0, 0, 3)])
def test_rotated_layout_renders(depth, pitch, yaw, seed):
    """The original's layout 2: bow-tie saddles at every cell corner, codes in the octagons."""
    render = render_at(ROTATED_6X4, depth, pitch_deg=pitch, yaw_deg=yaw, options=BENCHMARK_OPTIONS, seed=seed)
    det = detect(render.image, ROTATED_6X4)
    assert len(det) == int(render.visible.sum()) == 35
    err = _errors(render, det)
    assert err.max() < 0.15 and np.sqrt(np.mean(err ** 2)) <= 0.05
    assert det.rotation == 0 and not det.mirrored
    mirrored = detect(cv2.flip(render.image, 1), ROTATED_6X4)
    assert mirrored.mirrored and len(mirrored) == 35


def test_rotated_layout_occluded_and_cut():
    bar = Occluder.bar((-20.0, 60.0), (150.0, 110.0), 30.0)
    render = render_at(ROTATED_6X4, 1500, pitch_deg=20, options=BENCHMARK_OPTIONS.with_(occluders=(bar,)), seed=4)
    det = detect(render.image, ROTATED_6X4)
    visible = {(int(r), int(c)) for r, c, v in zip(render.rows, render.cols, render.visible) if v}
    assert len(visible) < 35 and len(set(zip(det.rows.tolist(), det.cols.tolist())) & visible) >= 0.9 * len(visible)
    assert _errors(render, det).max() < 0.5
    cut = render_at(ROTATED_6X4, 1200, offset_mm=(-250.0, 0.0), options=BENCHMARK_OPTIONS, seed=5)
    det = detect(cut.image, ROTATED_6X4)
    assert 5 <= int(cut.visible.sum()) < 35 and len(det) >= int(cut.visible.sum()) - 1
    assert _errors(cut, det).max() < 0.5


def test_original_rotated_pdf_warped_into_a_scene(caltag_ref):
    """The original generator's rotated-6x4.pdf at 150 dpi, then seen by a tilted camera."""
    import pypdfium2 as pdfium
    page = pdfium.PdfDocument(str(caltag_ref / "rotated-6x4.pdf"))[0]
    sheet = page.render(scale=150 / 72, grayscale=True).to_numpy()
    sheet = sheet[..., 0] if sheet.ndim == 3 else sheet
    layout = import_mat(caltag_ref / "rotated-6x4.mat", square_mm=25.4)
    flat = detect(sheet, layout)
    assert len(flat) == 35 and sorted(flat.ids) == sorted(layout.ids.ravel().tolist()) and flat.rotation == 0
    h, w = sheet.shape
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = np.float32([[420, 60], [1010, 160], [930, 900], [330, 820]])
    M = cv2.getPerspectiveTransform(src, dst)
    rng = np.random.default_rng(0)
    scene = cv2.warpPerspective(sheet, M, (1280, 960), flags=cv2.INTER_AREA, borderValue=90).astype(float)
    scene = cv2.GaussianBlur(scene, (0, 0), 0.6) + rng.normal(0, 2.5, scene.shape)
    det = detect(np.clip(scene, 0, 255).astype(np.uint8), layout)
    assert len(det) == 35 and not det.mirrored
    expected = cv2.perspectiveTransform(flat.image_px.reshape(-1, 1, 2), M).reshape(-1, 2)
    assert np.array_equal(det.rows, flat.rows) and np.array_equal(det.cols, flat.cols)
    assert np.max(np.hypot(*(det.image_px - expected).T)) < 0.25


def test_rotated_layout_pose():
    from workbench.pose.image import pose_from_image
    camera = from_values(3172.0, 3172.0, 639.5, 479.5, 1280, 960)
    render = render_at(ROTATED_6X4, 2500, pitch_deg=30, camera=camera, options=BENCHMARK_OPTIONS, seed=7)
    res = pose_from_image(render.image, ROTATED_6X4, camera)
    centre = render.R @ np.array([*ROTATED_6X4.centre_mm(), 0.0]) + render.t
    assert res.pose.ok and len(res.rows) == 35 and abs(res.pose.depth_mm - centre[2]) < 5.0


def test_options_are_checked():
    with pytest.raises(UserError, match="refiner"):
        DetectOptions(refiner="magic")


def test_mirrored_photo_gives_the_true_grid_positions(test1):
    """A webcam that mirrors its picture: the original's photo flipped left-right."""
    layout, image, ref = test1
    det = detect(cv2.flip(image, 1), layout)
    assert det.mirrored and len(det) == 45 and len(det.ids) == 32
    flipped_ref = ref.copy()
    flipped_ref[:, 2] = image.shape[1] - 1 - ref[:, 2]
    assert _distances(det, flipped_ref).max() <= 0.30
    assert not detect(cv2.flip(image, 1), layout, DetectOptions(mirrored=False)).ok


def test_mirrored_render_is_read_and_flagged():
    render = render_at(LAYOUT_228, 4000, pitch_deg=25, yaw_deg=10, options=BENCHMARK_OPTIONS, seed=5)
    det = detect(cv2.flip(render.image, 1), LAYOUT_228)
    assert det.mirrored and len(det) == 25
    truth = {(int(r), int(c)): (render.image.shape[1] - 1 - p[0], p[1])
             for r, c, p in zip(render.rows, render.cols, render.points_px)}
    err = [np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(det.rows, det.cols, det.image_px)]
    assert max(err) < 0.15
    assert det.to_json("x.png")["mirrored"] is True
    assert not detect(render.image, LAYOUT_228).mirrored


def test_pose_refuses_a_mirrored_board_and_unmirror_recovers_it():
    from workbench.pose.image import pose_from_image
    camera = from_values(3172.0, 3172.0, 639.5, 479.5, 1280, 960)
    render = render_at(LAYOUT_228, 3000, pitch_deg=30, camera=camera, options=BENCHMARK_OPTIONS, seed=6)
    stored = cv2.flip(render.image, 1)  # what a mirroring webcam saves
    with pytest.raises(UserError, match="mirrored.*--unmirror"):
        pose_from_image(stored, LAYOUT_228, camera, refine="off")
    res = pose_from_image(stored, LAYOUT_228, camera, refine="off", unmirror=True)
    assert res.pose.ok and len(res.rows) == 25
    centre = render.R @ np.array([*LAYOUT_228.centre_mm(), 0.0]) + render.t
    assert abs(res.pose.depth_mm - centre[2]) < 5.0


def test_rotated_layout_as_a_calibration_target(tmp_path):
    from workbench.caltag.layout import save_layout
    from workbench.targets import parse_target
    path = save_layout(ROTATED_6X4, tmp_path / "rot.json")
    target = parse_target(f"caltag:{path}")
    render = render_at(ROTATED_6X4, 1800, pitch_deg=35, yaw_deg=15, options=BENCHMARK_OPTIONS, seed=8)
    found = target.find(render.image)
    assert found is not None and len(found) == 35
    truth = render.points_px[found.ids]  # ids index the layout's grid_indices order
    assert np.max(np.hypot(*(found.image_px - truth).T)) < 0.15
    np.testing.assert_allclose(found.object_mm, ROTATED_6X4.points_3d_mm()[found.ids])


def test_tiny_image_is_one_line_error():
    """Issue 10: a 1 x 1 image ended in a traceback."""
    with pytest.raises(UserError, match="1 x 1 px, too small"):
        detect(np.zeros((1, 1), np.uint8), LAYOUT_228)
    with pytest.raises(UserError, match="not an image"):
        detect(np.zeros((20, 20, 7), np.uint8), LAYOUT_228)


def test_48_mp_noise_frame_is_searched_at_a_bounded_size():
    """Issue 10: a 48 MP noise image took 63 s and 646 MB: the search is now scaled to the frame
    (the quads are looked for in a 1333 x 1000 image) and bounded in quads per pass."""
    from workbench.caltag.detect import search_scales
    scales = search_scales((6000, 8000), DetectOptions())
    assert scales == (12.0, 6.0) and search_scales((960, 1280), DetectOptions()) == (2, 1)
    noise = np.random.default_rng(0).integers(0, 256, (6000, 8000), dtype=np.uint8)
    assert len(detect(noise, LAYOUT_228)) == 0


def test_high_resolution_frame_finds_the_board_at_the_same_range():
    """4000 x 3000 with the same field of view as the paper camera: the search scales with it."""
    low = from_values(3172.2, 3144.8, 589.1, 484.6, 1280, 960)
    k = 4000 / 1280
    high = from_values(3172.2 * k, 3144.8 * k, 589.6 * k, 485.1 * k, 4000, 3000)
    for depth in (4000, 14000):
        dets = [detect(render_at(LAYOUT_228, depth, pitch_deg=20, camera=cam, options=BENCHMARK_OPTIONS,
                                 seed=2).image, LAYOUT_228) for cam in (low, high)]
        assert [len(d) for d in dets] == [25, 25]


def test_large_frame_without_its_float_copy_gives_the_same_detection(monkeypatch):
    """A 4000 x 3000 8-bit frame is read through LazyGrey (no 48 MB float copy): the detection
    is identical, point for point, to the one on the whole float copy."""
    import workbench.caltag.detect as det
    k = 4000 / 1280
    high = from_values(3172.2 * k, 3144.8 * k, 589.6 * k, 485.1 * k, 4000, 3000)
    image = render_at(LAYOUT_228, 8000, pitch_deg=20, camera=high, options=BENCHMARK_OPTIONS, seed=1).image
    grey, _ = det.search_images(image)
    assert type(grey).__name__ == "LazyGrey"
    lazy = detect(image, LAYOUT_228)
    monkeypatch.setattr(det, "LAZY_GREY_PX", image.size)  # this frame now gets the float copy
    assert isinstance(det.search_images(image)[0], np.ndarray)
    whole = detect(image, LAYOUT_228)
    assert len(lazy) == 25
    np.testing.assert_array_equal(lazy.image_px, whole.image_px)
    np.testing.assert_array_equal(lazy.quality, whole.quality)


def _blurred_saddle(shape, centre, angles_rad, blur_px):
    """Grey image of two straight edges crossing at ``centre`` (px), each an erf of ``blur_px``."""
    from scipy.special import erf
    y, x = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    s = np.ones(shape)
    for a in angles_rad:
        s *= erf(((x - centre[0]) * np.sin(a) - (y - centre[1]) * np.cos(a)) / (blur_px * np.sqrt(2)))
    return (0.5 + 0.4 * s).astype(np.float32)


def test_saddles_near_the_image_edge_are_exact_or_dropped():
    """Saddles 3-12 px from the image edge, started 1-3 px off: every point refined ``ok`` is within
    0.1 px of the truth (before the edge-clean second fit: up to 15 px off at 3-6 px), and from
    4 px on nearly all are kept."""
    from workbench.caltag.detect import refine_points
    rng = np.random.default_rng(1)
    kept = {True: 0, False: 0}
    for _ in range(240):
        dist = rng.uniform(3, 12)
        centre = np.array([rng.uniform(30, 170), rng.uniform(30, 120)])
        side = rng.integers(4)
        centre[side % 2] = dist if side < 2 else (199, 149)[side % 2] - dist
        a1 = rng.uniform(0, np.pi)
        img = _blurred_saddle((150, 200), centre, (a1, a1 + rng.uniform(0.6, np.pi - 0.6)), rng.uniform(0.5, 1.5))
        img += rng.normal(0, 0.01, img.shape).astype(np.float32)
        square_px = rng.uniform(15, 90)
        start = centre + rng.normal(0, square_px / 40, 2)
        ref = refine_points(img, start[None], square_px, DetectOptions())
        if ref.ok[0]:
            assert np.hypot(*(ref.points_px[0] - centre)) <= 0.1, (dist, square_px)
        if dist >= 4:
            kept[bool(ref.ok[0])] += 1
    assert kept[True] >= 0.93 * (kept[True] + kept[False])


def test_board_cut_by_the_image_edge_is_exact_up_to_the_edge():
    """A near board cut by the image edge, a saddle 5.9 px from it: every point within 0.1 px
    (before the edge-clean second fit that one was 0.35 px off)."""
    opts = SceneOptions(blur_px=0.6, noise=0.01, lighting=0.0, clutter=False, jpeg_quality=None, supersample=16)
    render = render_at(LAYOUT_228, 1344, roll_deg=24.6, pitch_deg=0.9, offset_mm=(170.0, -63.0), options=opts,
                       seed=0)
    h, w = render.image.shape[:2]
    edge = np.min(np.column_stack([render.points_px, [w - 1, h - 1] - render.points_px]), axis=1)
    assert 3 <= edge.min() <= 6
    det = detect(render.image, LAYOUT_228)
    assert len(det) == int(render.visible.sum()) == 25
    assert _errors(render, det).max() <= 0.1


def test_round_retry_finds_boards_turned_45_deg_with_small_squares():
    """14.5 px squares turned 45 deg in the image plane: the square erosion leaves the dark squares
    joined (on these seeds the default found no board, bench_detect_turned.py); the round-erosion
    retry finds every point, at their true grid positions, and changes nothing where the default
    already found the board."""
    retry = DetectOptions(round_retry=True)
    for seed in (1, 2):
        render = render_at(LAYOUT_228, 10000, roll_deg=45, options=BENCHMARK_OPTIONS, seed=seed)
        det = detect(render.image, LAYOUT_228, retry)
        assert len(det) == 25
        truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
        err = [np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(det.rows, det.cols, det.image_px)]
        assert max(err) < 0.5
    upright = render_at(LAYOUT_228, 10000, options=BENCHMARK_OPTIONS, seed=1).image
    a, b = detect(upright, LAYOUT_228), detect(upright, LAYOUT_228, retry)
    assert len(a) == 25
    np.testing.assert_array_equal(a.image_px, b.image_px)



def _rescues(monkeypatch) -> list[int]:
    """Record the number of candidate quads of every single-quad rescue of the detector."""
    import workbench.caltag.detect as det

    calls: list[int] = []
    real = det._single_seeds

    def counting(grey, quads, *args, **kwargs):
        calls.append(len(quads))
        return real(grey, quads, *args, **kwargs)

    monkeypatch.setattr(det, "_single_seeds", counting)
    return calls


def test_a_frame_whose_quads_show_no_checker_skips_the_single_quad_rescue(monkeypatch):
    # the speed benchmark's first marker-free frame: none of its clutter's quads shows the checker
    # at two corners, so no single quad can seed a board (a seed shows it at all four); before,
    # the rescue refined the corners of every small quad of every marker-free frame
    image = render_at(LAYOUT_228, 5000, offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=2000).image
    calls = _rescues(monkeypatch)
    assert not detect(image, LAYOUT_228).ok
    assert calls == []


def test_a_long_range_board_that_needs_the_rescue_still_gets_it(monkeypatch):
    # 14.5 m, pitch 45 deg (bench_detect_range.py): no lattice at all; the board is seeded by a
    # single quad, whose unrefined corners show the checker at two corners
    render = render_at(LAYOUT_228, 14500, pitch_deg=45.0, options=BENCHMARK_OPTIONS, seed=2)
    calls = _rescues(monkeypatch)
    found = detect(render.image, LAYOUT_228)
    assert len(calls) == 1
    truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
    assert len(found) == 25
    assert max(np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(found.rows, found.cols, found.image_px)) < 0.5


def test_a_board_whose_dark_squares_merge_is_found_by_its_light_squares():
    # bench_detect_subpixel.py's 8 m frame 4 (roll -30, pitch -22, yaw -22 deg, 20 px squares):
    # the dark squares stay joined (two dark quads, neither showing the checker) and only the
    # light squares form the lattice - so the full-resolution light pass cannot be skipped on
    # the dark squares' evidence (a gate that did lost this frame)
    roll, pitch, yaw = np.random.default_rng(1004).uniform(-30, 30, 3)
    opts = SceneOptions(blur_px=0.6, noise=0.01, lighting=0.0, clutter=False, jpeg_quality=None, supersample=16)
    render = render_at(LAYOUT_228, 8000, roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw, options=opts, seed=4)
    found = detect(render.image, LAYOUT_228)
    truth = {(int(r), int(c)): p for r, c, p in zip(render.rows, render.cols, render.points_px)}
    assert len(found) == 25
    assert max(np.hypot(*(p - truth[(int(r), int(c))])) for r, c, p in zip(found.rows, found.cols, found.image_px)) < 0.1
