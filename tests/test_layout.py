import json

import numpy as np
import pytest
import scipy.io

from workbench.caltag.layout import create_layout, load_layout, save_layout
from workbench.caltag.matfile import export_mat, import_mat
from workbench.caltag.raster import pattern_intensity, rasterize
from workbench.errors import UserError


def test_saddle_points_follow_board_frame():
    lay = create_layout(4, 4, 57.0)
    r, c = lay.grid_indices()
    assert len(r) == 25 and lay.n_points == 25
    assert np.allclose(lay.point_mm(2, 3), [171.0, 114.0])
    assert lay.width_mm == pytest.approx(5 * 57.0)


def test_checker_colours_and_bits():
    lay = create_layout(8, 4, 8.0)  # 1 mm code units
    # marker (0, 0) is white ((0+1)+(0+1) even); marker (0, 1) black
    assert pattern_intensity(lay, 0.5, 0.5) and not pattern_intensity(lay, 8.5, 0.5)
    # bit 0 of marker (0, 0) (code 197, bit 0 = 1): bottom-right dot, unit square [5,6]x[2,3]
    assert pattern_intensity(lay, 5.5, 2.5)
    # bit 1 = 0 -> black dot at [4,5]x[2,3] on the white square
    assert not pattern_intensity(lay, 4.5, 2.5)
    # border strips continue the checker: (-1, -1) corner is white, (-1, 0) black
    assert pattern_intensity(lay, -2, -2) and not pattern_intensity(lay, 2, -2)
    assert pattern_intensity(lay, -5, -5)  # outside: paper


def test_rotated_layout_has_bowties_at_grid_points():
    lay = create_layout(6, 4, 8.0, kind="rotated")
    assert not pattern_intensity(lay, 0.5, 0.5) and not pattern_intensity(lay, -0.5, -0.5)
    assert pattern_intensity(lay, 0.5, -0.5) and pattern_intensity(lay, -0.5, 0.5)
    assert not pattern_intensity(lay, 4.0, 1.0)  # inside the octagon, below the code


def test_layout_file_round_trip(tmp_path):
    lay = create_layout(3, 5, 40.0, offset=7)
    path = save_layout(lay, tmp_path / "m.json")
    data = json.loads(path.read_text())
    assert data["format"] == 1 and data["kind"] == "checker" and "board_frame" in data
    back = load_layout(path)
    assert np.array_equal(back.ids, lay.ids) and back.square_mm == 40.0 and back.offset == 7
    with pytest.raises(UserError, match="already exists"):
        save_layout(lay, path)


@pytest.mark.parametrize("content", ["{", "[]", '{"type": "caltag-layout", "format": 1}'])
def test_invalid_layout_files_are_user_errors(tmp_path, content):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(UserError, match="bad.json"):
        load_layout(p)


def test_import_and_export_mat_reproduce_output_mat(caltag_ref, tmp_path):
    ref = scipy.io.loadmat(caltag_ref / "output.mat")
    lay = import_mat(caltag_ref / "output.mat", scale_unit="in")
    assert (lay.rows, lay.cols, lay.square_mm, lay.kind) == (8, 4, 25.4, "checker")
    ours = create_layout(8, 4, 25.4)
    export_mat(ours, tmp_path / "o.mat")
    out = scipy.io.loadmat(tmp_path / "o.mat")
    for key in ("CODE", "ID", "resPattern", "resMarker", "resCode", "idBits", "crcBits", "layout", "minHamming"):
        assert np.array_equal(out[key], ref[key]), key


def test_import_rotated_mat(caltag_ref):
    lay = import_mat(caltag_ref / "rotated-6x4.mat", square_mm=25.4)
    assert lay.kind == "rotated" and lay.ids[0].tolist() == [3, 5, 6, 7]


def test_import_mat_needs_a_scale(caltag_ref, tmp_path):
    with pytest.raises(UserError, match="--square-mm"):
        import_mat(caltag_ref / "output.mat")
    scipy.io.savemat(tmp_path / "x.mat", {"foo": 1})
    with pytest.raises(UserError, match="missing field"):
        import_mat(tmp_path / "x.mat", square_mm=10)
    (tmp_path / "y.mat").write_text("not a mat file")
    with pytest.raises(UserError, match="not a MATLAB"):
        import_mat(tmp_path / "y.mat", square_mm=10)


def test_raster_is_exact_at_pixel_centres():
    lay = create_layout(2, 2, 8.0)
    img = rasterize(lay, px_per_mm=1.0)
    assert img.shape == (24, 24)
    # pixel (i, j) centre = (x_min + j + .5, y_max - i - .5): marker (0,0) white square
    assert img[23 - 4 - 6, 4 + 1] == 1.0
    aa = rasterize(lay, px_per_mm=1.3, supersample=4)
    assert ((aa > 0) & (aa < 1)).any()


def test_outputs_are_ordinary_readable_files(tmp_path):
    import os
    path = save_layout(create_layout(1, 1, 10.0), tmp_path / "m.json")
    assert os.stat(path).st_mode & 0o044 == 0o044 or os.umask(os.umask(0)) & 0o044


@pytest.mark.parametrize("field, value, needle", [
    ("rows", 4.5, "whole numbers"), ("cols", "4", "whole numbers"), ("rows", True, "whole numbers"),
    ("square_mm", 1e-9, "square size"), ("square_mm", -3, "square size"), ("square_mm", "nan", "square size")])
def test_layout_file_values_are_checked_not_coerced(tmp_path, field, value, needle):
    """Issue 10: `rows: 4.5` became 4 and `square_mm: 1e-9` was accepted."""
    data = create_layout(4, 4, 45.6).to_dict()
    data[field] = value
    p = tmp_path / "m.json"
    p.write_text(json.dumps(data))
    with pytest.raises(UserError, match=needle) as err:
        load_layout(p)
    assert "m.json" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("scale", [float("nan"), -1.0, 0.0, 1e-9])
def test_import_mat_refuses_a_square_that_loading_would_reject(caltag_ref, tmp_path, scale):
    """Issue 10: import-mat wrote layouts (NaN/negative/zero square) that loading rejected later."""
    mat = scipy.io.loadmat(caltag_ref / "output.mat")
    mat["scale"] = np.array([[scale]])
    scipy.io.savemat(tmp_path / "s.mat", {k: v for k, v in mat.items() if not k.startswith("__")})
    with pytest.raises(UserError, match="s.mat.*--square-mm"):
        import_mat(tmp_path / "s.mat", scale_unit="in")
