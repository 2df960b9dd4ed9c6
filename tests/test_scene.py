"""The scene renderer agrees with the camera model's forward projection."""

import json

import cv2
import numpy as np
import pytest

from workbench.camera import from_values, paper_camera
from workbench.caltag.layout import create_layout, save_layout
from workbench.cli import main
from workbench.errors import UserError
from workbench.pose.angles import pose_looking_at_centre
from workbench.simulate.occlusion import Occluder
from workbench.simulate.options import BENCHMARK_OPTIONS, NOISELESS_OPTIONS, SceneOptions
from workbench.simulate.rays import normalized_rays, rays_to_board
from workbench.simulate.scene import render_at, render_background, render_scene


def small_camera():
    """A 400 x 300 camera with strong distortion, so that geometry errors show."""
    return from_values(900.0, 905.0, 203.3, 148.7, 400, 300, k1=-0.25, k2=0.12, p1=0.002, p2=-0.001, k3=-0.05)


@pytest.mark.parametrize("camera", [paper_camera(), small_camera()], ids=["paper", "distorted"])
def test_rays_invert_the_forward_projection(camera):
    """Pixels of projected board points, back through the renderer's rays, land
    on the same board points: < 0.005 px after re-projection."""
    rng = np.random.default_rng(3)
    R, t = pose_looking_at_centre((100.0, 80.0), 900.0, 12.0, 35.0, -20.0)
    board = np.column_stack([rng.uniform(-150, 350, 400), rng.uniform(-150, 300, 400), np.zeros(400)])
    px = camera.project(board, R, t)
    keep = (px[:, 0] > -2) & (px[:, 0] < camera.width + 2) & (px[:, 1] > -2) & (px[:, 1] < camera.height + 2)
    assert keep.sum() > 50
    px = px[keep]
    xn, yn = normalized_rays(camera, px[:, 0], px[:, 1])
    bx, by, front = rays_to_board(R, t, xn, yn)
    assert front.all()
    back = camera.project(np.column_stack([bx, by, np.zeros(len(bx))]), R, t)
    assert np.abs(back - px).max() < 0.005


def _edge_x_at_row(camera, R, t, x_mm, y_mm_range, row):
    """Image x where the board line x = x_mm crosses image row ``row``."""
    ys = np.linspace(*y_mm_range, 2000)
    px = camera.project(np.column_stack([np.full_like(ys, x_mm), ys, np.zeros_like(ys)]), R, t)
    order = np.argsort(px[:, 1])
    return float(np.interp(row, px[order, 1], px[order, 0]))


def test_rendered_edges_sit_where_the_geometry_says():
    """On a noiseless, blur-free, 16x super-sampled 16-bit render, the
    intensity-weighted position of vertical edges between squares matches the
    projected edge within 0.05 px on every row (mean within 0.02 px)."""
    camera = small_camera()
    layout = create_layout(3, 3, 40.0)
    R, t = pose_looking_at_centre(layout.centre_mm(), 520.0, roll_deg=6.0, pitch_deg=25.0, yaw_deg=15.0)
    options = NOISELESS_OPTIONS.with_(supersample=16, bit_depth=16)
    render = render_scene(layout, camera, R, t, options)
    img = render.image.astype(float) / 65535.0
    black, white = options.paper_black, options.paper_white
    s, unit = layout.square_mm, layout.dot_mm
    errors = []
    for r in range(3):
        for c in range(2):  # the edge between marker (r, c) and (r, c + 1)
            x_mm = (c + 1) * s
            y_band = (r * s + 1.5 * unit, (r + 1) * s - 1.5 * unit)
            top_bottom = camera.project(np.array([[x_mm, y, 0.0] for y in y_band]), R, t)
            left_is_white = (r + c) % 2 == 0
            for row in range(int(np.ceil(top_bottom[:, 1].min())) + 1, int(np.floor(top_bottom[:, 1].max())) - 1):
                x_true = _edge_x_at_row(camera, R, t, x_mm, (r * s, (r + 1) * s), row)
                half = 0.6 * unit * camera.fx / t[2]  # stays inside the dot-free strip
                ja, jb = int(np.floor(x_true - half)), int(np.ceil(x_true + half))
                frac_white = (img[row, ja:jb + 1] - black) / (white - black)
                frac_left = frac_white if left_is_white else 1.0 - frac_white
                errors.append((ja - 0.5 + frac_left.sum()) - x_true)
    errors = np.array(errors)
    assert len(errors) > 100
    assert np.abs(errors).max() < 0.05
    assert abs(errors.mean()) < 0.02


def test_points_are_the_projected_saddles_and_visibility():
    layout = create_layout(4, 4, 57.0)
    render = render_at(layout, 3000.0, pitch_deg=30.0, yaw_deg=-10.0, seed=4)
    R, t = pose_looking_at_centre(layout.centre_mm(), 3000.0, 0.0, 30.0, -10.0)
    np.testing.assert_allclose(render.points_px, paper_camera().project(layout.points_3d_mm(), R, t), atol=1e-9)
    rows, cols = layout.grid_indices()
    assert (render.rows == rows).all() and (render.cols == cols).all()
    assert render.visible.all() and render.image.dtype == np.uint8 and render.image.shape == (960, 1280)
    # Shifted so the left columns fall outside the image: those points are not visible.
    cut = render_at(layout, 3000.0, offset_mm=(-520.0, 0.0), options=NOISELESS_OPTIONS)
    outside = cut.points_px[:, 0] < 3.0
    assert outside.any() and (~outside).any()
    assert not cut.visible[outside].any() and cut.visible[~outside].all()


def test_occluded_points_are_flagged():
    layout = create_layout(4, 4, 57.0)
    disc = Occluder.disc((57.0, 57.0), 20.0, colour=0.5)  # covers saddle (1, 1) only
    bar = Occluder.bar((0.0, 0.0), (1279.0, 0.0), 10.0, frame="image")  # nowhere near the marker
    render = render_at(layout, 2500.0, options=NOISELESS_OPTIONS.with_(occluders=(disc, bar)))
    hidden = (render.rows == 1) & (render.cols == 1)
    assert not render.visible[hidden].any() and render.occluded[hidden].all()
    assert render.visible[~hidden].all()
    # The disc is painted: the saddle's pixel shows the occluder's grey.
    x, y = np.round(render.points_px[hidden][0]).astype(int)
    assert abs(render.image[y, x] / 255.0 - 0.5) < 0.01
    # An image-frame disc over a point hides it, and a point 3 px outside its rim does not.
    p = render.points_px[(render.rows == 3) & (render.cols == 2)][0]
    q = render.points_px[(render.rows == 0) & (render.cols == 4)][0]
    occ = (Occluder.disc(p, 4.0, frame="image"), Occluder.disc(q + (7.0, 0.0), 4.0, frame="image"))
    r2 = render_at(layout, 2500.0, options=NOISELESS_OPTIONS.with_(occluders=occ))
    assert not r2.visible[(r2.rows == 3) & (r2.cols == 2)].any()
    assert r2.visible[(r2.rows == 0) & (r2.cols == 4)].all()
    assert r2.visible.sum() == layout.n_points - 1


def test_same_seed_same_image_other_seed_differs():
    layout = create_layout(4, 4, 57.0)
    a = render_at(layout, 6000.0, pitch_deg=20.0, seed=11)
    b = render_at(layout, 6000.0, pitch_deg=20.0, seed=11)
    c = render_at(layout, 6000.0, pitch_deg=20.0, seed=12)
    assert np.array_equal(a.image, b.image)
    assert np.mean(a.image != c.image) > 0.5


def test_noise_level_and_sixteen_bit_output():
    layout = create_layout(4, 4, 57.0)
    opts = SceneOptions(blur_px=0.0, noise=0.01, lighting=0.0, clutter=False, jpeg_quality=None, bit_depth=16)
    render = render_at(layout, 8000.0, options=opts, seed=2)
    assert render.image.dtype == np.uint16
    corner = render.image[:200, :200].astype(float) / 65535.0  # plain background
    assert abs(corner.mean() - opts.background) < 0.002
    assert abs(corner.std() - 0.01) < 0.001
    # Square interiors hit the paper levels: ink 0.08, paper 0.85 of full scale.
    clean = render_at(layout, 2000.0, options=NOISELESS_OPTIONS.with_(bit_depth=16))
    img = clean.image.astype(float) / 65535.0
    assert abs(np.percentile(img, 99.5) - 0.85) < 0.002
    assert np.isclose(np.percentile(img[img < 0.3], 50), 0.08, atol=0.002)


def test_back_facing_board_shows_no_pattern_and_no_points():
    layout = create_layout(2, 2, 57.0)
    render = render_at(layout, 2000.0, yaw_deg=180.0, options=NOISELESS_OPTIONS)
    assert not render.visible.any()
    assert render.image.min() >= round(NOISELESS_OPTIONS.background * 255) - 1


def test_bad_options_are_user_errors():
    with pytest.raises(UserError):
        SceneOptions(bit_depth=12)
    with pytest.raises(UserError):
        SceneOptions(jpeg_quality=0)
    with pytest.raises(UserError):
        SceneOptions(paper_black=0.9, paper_white=0.8)
    with pytest.raises(UserError):
        Occluder.bar((0, 0), (1, 1), 0.0)


def test_cli_writes_image_and_truth(tmp_path):
    layout = create_layout(4, 4, 57.0)
    marker = tmp_path / "m.json"
    save_layout(layout, marker)
    out = tmp_path / "f.png"
    args = ["simulate", "frame", "--marker", str(marker), "--depth-mm", "7000", "--pitch-deg", "40",
            "--seed", "5", "--out", str(out)]
    assert main(args) == 0
    truth = json.loads(out.with_suffix(".json").read_text())
    img = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    again = render_at(layout, 7000.0, pitch_deg=40.0, options=BENCHMARK_OPTIONS, seed=5)  # CLI defaults
    assert np.array_equal(img, again.image)
    pts = np.array([[p["x"], p["y"]] for p in truth["points"]])
    np.testing.assert_allclose(pts, again.points_px, atol=1e-9)
    assert [p["row"] for p in truth["points"]] == again.rows.tolist()
    assert truth["pose"]["depth_mm"] == pytest.approx(7000.0)
    assert truth["pose"]["pitch_deg"] == pytest.approx(40.0)
    assert main(args) == 2  # refuses to overwrite without --force
    assert main(args + ["--force"]) == 0



def test_cli_unknown_image_suffix_is_a_user_error_and_writes_nothing(tmp_path, capsys):
    marker = tmp_path / "m.json"
    save_layout(create_layout(4, 4, 57.0), marker)
    for name in ("f.jpgx", "f"):
        out = tmp_path / name
        assert main(["simulate", "frame", "--marker", str(marker), "--depth-mm", "7000", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert str(out) in err and ".png" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]

@pytest.mark.parametrize("kind", ["checker", "rotated"])
@pytest.mark.parametrize("depth_mm, angles", [(600.0, (20.0, 55.0, 10.0)), (1500.0, (45.0, 0.0, 0.0))])
def test_adaptive_supersampling_equals_full_supersampling(kind, depth_mm, angles, monkeypatch):
    """Super-sampling only the pixels near edges gives the same image as
    super-sampling every pixel (16-bit, noiseless): no feature tip is missed."""
    import workbench.simulate.sampling as sampling
    layout = create_layout(3, 3, 40.0, kind=kind)
    camera = small_camera()
    R, t = pose_looking_at_centre(layout.centre_mm(), depth_mm, *angles)
    occluders = (Occluder.disc((30.0, 50.0), 9.0, colour=0.6), Occluder.bar((-20, 10), (140, 90), 7.0, colour=0.2),
                 Occluder.polygon([(70, 70), (130, 75), (90, 100), (100, 80)], colour=0.5))
    options = NOISELESS_OPTIONS.with_(supersample=6, bit_depth=16, occluders=occluders)
    adaptive = render_scene(layout, camera, R, t, options).image.astype(int)
    monkeypatch.setattr(sampling, "_ADAPTIVE", False)
    full = render_scene(layout, camera, R, t, options).image.astype(int)
    assert np.abs(adaptive - full).max() <= 1
    assert np.count_nonzero(full != round(options.background * 65535)) > 2000


def test_background_scenes_and_distractors():
    plain = render_background(options=NOISELESS_OPTIONS)
    assert len(plain.points_px) == 0 and plain.image.shape == (960, 1280)
    assert (plain.image == round(NOISELESS_OPTIONS.background * 255)).all()
    clutter = render_background(options=BENCHMARK_OPTIONS, seed=1)
    tricky = render_background(options=BENCHMARK_OPTIONS.with_(distractors=True), seed=1)
    edges = lambda img: np.mean(np.abs(np.diff(img.astype(float), axis=1)) > 40)  # noqa: E731
    assert edges(clutter.image) > 0.001 and edges(tricky.image) > edges(clutter.image)


def test_far_off_axis_points_have_no_position():
    """Beyond the paper lens's fold (k2, k3 < 0) projectPoints lands in the
    wrong place; such points get NaN and are not visible."""
    layout = create_layout(4, 4, 57.0)
    render = render_at(layout, 1000.0, offset_mm=(1000.0, 0.0), options=NOISELESS_OPTIONS)
    assert not render.visible.any()
    assert np.isnan(render.points_px).any()


@pytest.mark.parametrize("maker", ["blobs", "bar"])
def test_random_occluders_cover_the_asked_fraction(maker):
    from workbench.simulate.occlusion import pattern_coverage, random_bar, random_blobs
    layout = create_layout(4, 4, 57.0)
    make = random_blobs if maker == "blobs" else random_bar
    for seed, fraction in ((1, 0.25), (2, 0.35)):
        occ = make(layout, fraction, seed=seed)
        assert abs(pattern_coverage(layout, occ) - fraction) < 0.005
    render = render_at(layout, 3000.0, pitch_deg=20.0, options=NOISELESS_OPTIONS.with_(occluders=tuple(occ)))
    hidden = np.zeros(layout.n_points, dtype=bool)
    for o in occ:
        hidden |= o.contains(*layout.points_mm().T)
    assert hidden.any() and not render.visible[hidden].any()
    assert 0.4 < render.visible.mean() < 0.9


def test_cli_occlusion_hides_points(tmp_path):
    marker = tmp_path / "m.json"
    save_layout(create_layout(4, 4, 57.0), marker)
    out = tmp_path / "occ.png"
    base = ["simulate", "frame", "--marker", str(marker), "--depth-mm", "4000", "--seed", "3"]
    assert main(base + ["--occlude", "bar", "--occlude-fraction", "0.3", "--out", str(out)]) == 0
    truth = json.loads(out.with_suffix(".json").read_text())
    assert truth["occluded_fraction"] == pytest.approx(0.3, abs=0.005)
    assert 0 < sum(not p["visible"] for p in truth["points"]) < 25
    assert main(base + ["--occlude", "bar", "--occlude-fraction", "1.5", "--out", str(tmp_path / "x.png")]) == 2


def test_image_bar_and_tiny_board_disc_paint_their_area():
    """Occluders paint exactly their area: an image-frame bar (rounded ends), and a
    board disc smaller than a pixel that falls between pixel corners."""
    plain = NOISELESS_OPTIONS.with_(bit_depth=16)
    bar = Occluder.bar((100.0, 200.3), (1100.0, 200.3), 20.0, frame="image", colour=0.0)
    img = render_background(options=plain.with_(occluders=(bar,))).image / 65535.0
    covered_px2 = (plain.background - img).sum() / plain.background
    assert covered_px2 == pytest.approx(1000 * 20 + np.pi * 10 ** 2, rel=0.002)
    layout = create_layout(1, 1, 57.0)
    centre_mm = (1.5 * layout.dot_mm, 1.5 * layout.dot_mm)  # white square (0, 0), mid dot cell
    dot = Occluder.disc(centre_mm, 0.2, colour=0.0)  # radius 0.32 px at 2 m
    options = plain.with_(supersample=16)
    ref = render_at(layout, 2000.0, options=options).image / 65535.0
    hit = render_at(layout, 2000.0, options=options.with_(occluders=(dot,)))
    R, t, cam = hit.R, hit.t, hit.camera
    area_px2 = np.pi * (0.2 * cam.fx / (R @ [*centre_mm, 0] + t)[2]) * (0.2 * cam.fy / (R @ [*centre_mm, 0] + t)[2])
    darker = (ref - hit.image / 65535.0).sum()
    assert darker == pytest.approx(options.paper_white * area_px2, rel=0.05)


def test_texture_renderer_matches_the_pattern_renderer():
    """A CALTag layout rasterised on its dot grid and rendered as a texture gives
    the same image as the pattern itself (same noise, clutter and lighting)."""
    from workbench.caltag.raster import rasterize
    from workbench.simulate.scene import render_texture
    layout = create_layout(3, 3, 40.0)
    texture = rasterize(layout, px_per_mm=2 / layout.dot_mm)  # 2 texels per dot, centre-sampled
    R, t = pose_looking_at_centre(layout.centre_mm(), 1500.0, 10.0, 35.0, -15.0)
    options = BENCHMARK_OPTIONS.with_(bit_depth=16)
    a = render_scene(layout, paper_camera(), R, t, options, seed=9)
    b = render_texture(texture, layout.extent_mm(), paper_camera(), R, t, options, seed=9,
                       points_mm=layout.points_mm(), margin_mm=layout.square_mm / 2)
    assert np.abs(a.image.astype(int) - b.image.astype(int)).max() <= 1
    np.testing.assert_allclose(b.points_px, a.points_px)
    assert (b.visible == a.visible).all()
    with pytest.raises(UserError):
        render_texture(np.zeros((4, 4, 3)), (0, 0, 10, 10), R=R, t=t)


def test_cli_with_a_mat_pattern_and_a_camera_file(tmp_path, caltag_ref):
    from workbench.camera import save_camera
    cam_path = tmp_path / "cam.yaml"
    save_camera(small_camera(), cam_path)
    out = tmp_path / "mat.png"
    assert main(["simulate", "frame", "--marker", str(caltag_ref / "rotated-6x4.mat"), "--square-mm", "30",
                 "--camera", str(cam_path), "--depth-mm", "900", "--pitch-deg", "20", "--no-clutter",
                 "--bit-depth", "16", "--jpeg-quality", "0", "--out", str(out)]) == 0
    img = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert img.shape == (300, 400) and img.dtype == np.uint16
    truth = json.loads(out.with_suffix(".json").read_text())
    assert truth["camera"]["fx"] == 900.0 and truth["marker"]["kind"] == "rotated"
    assert len(truth["points"]) == 35 and all(p["visible"] for p in truth["points"])


def test_lighting_field_and_jpeg_are_applied():
    from workbench.simulate.sensor import lighting_field
    field = lighting_field(np.random.default_rng(5), 1280, 960, 0.15)
    assert field.min() >= 0.85 - 1e-6 and field.max() <= 1.15 + 1e-6
    assert field.max() - field.min() > 0.1
    layout = create_layout(4, 4, 57.0)
    raw = render_at(layout, 3000.0, options=BENCHMARK_OPTIONS.with_(jpeg_quality=None), seed=2).image
    jpg = render_at(layout, 3000.0, options=BENCHMARK_OPTIONS, seed=2).image
    rms = np.sqrt(np.mean((raw.astype(float) - jpg) ** 2))
    assert 0.3 < rms < 4.0  # JPEG 90 changes the noisy image by a few grey levels


@pytest.mark.parametrize("kind", ["checker", "rotated"])
def test_quadtree_refinement_equals_flat_supersampling(kind, monkeypatch):
    """At 16 x 16 samples, refining edge pixels by quadtree gives the image of
    sampling them all (16-bit, noiseless, with a board occluder)."""
    import workbench.simulate.sampling as sampling
    layout = create_layout(3, 3, 40.0, kind=kind)
    R, t = pose_looking_at_centre(layout.centre_mm(), 700.0, 30.0, 40.0, -10.0)
    occluders = (Occluder.disc((30.0, 50.0), 9.0, colour=0.6), Occluder.bar((-20, 10), (140, 90), 7.0, colour=0.2),
                 Occluder.polygon([(70, 70), (130, 75), (90, 100), (100, 80)], colour=0.5))
    options = NOISELESS_OPTIONS.with_(supersample=16, bit_depth=16, occluders=occluders)
    quad = render_scene(layout, small_camera(), R, t, options).image.astype(int)
    monkeypatch.setattr(sampling, "_QUADTREE", False)
    flat = render_scene(layout, small_camera(), R, t, options).image.astype(int)
    assert np.abs(quad - flat).max() <= 1


@pytest.mark.parametrize("extra, words", [
    (["--blur-px", "1e6"], "--blur-px must be at most 100 px"),
    (["--depth-mm", "inf"], "--depth-mm must be a positive distance"),
    (["--pitch-deg", "nan"], "--pitch-deg must be a finite number"),
    (["--seed", "-1"], "--seed must be a whole number >= 0"),
    (["--supersample", "1000"], "--supersample must be at most 64"),
])
def test_simulate_frame_bad_numbers_are_one_line_and_write_nothing(tmp_path, capsys, extra, words):
    marker = save_layout(create_layout(4, 4, 45.6), tmp_path / "m.json")
    argv = ["simulate", "frame", "--marker", str(marker), "--depth-mm", "3000", *extra,
            "--out", str(tmp_path / "f.png")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]


def test_a_camera_too_small_to_render_is_refused(tmp_path):
    tiny = from_values(100, 100, 0, 0, 1, 1)
    with pytest.raises(UserError, match="1 x 1 px; rendering needs at least 16 px"):
        render_at(create_layout(4, 4, 45.6), 3000, camera=tiny)


def test_an_unknown_preset_lists_every_preset(tmp_path, capsys):
    """`simulate session --preset nope` offered "paper-2021 or smoke", leaving out excavator-rig."""
    assert main(["simulate", "session", "--preset", "nope", "--out", str(tmp_path / "s")]) == 2
    assert "choose paper-2021, smoke or excavator-rig" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
