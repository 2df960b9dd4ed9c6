"""`workbench marker ...` through workbench.cli.main: outputs, JSON and every bad input."""

import json

import numpy as np
import pypdfium2 as pdfium
import pytest
import scipy.io

from workbench.caltag.layout import load_layout
from workbench.camera import paper_camera, save_camera
from workbench.cli import main
from tests.conftest import ROOT


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_create_writes_pdf_and_layout(tmp_path, capsys):
    code, out, err = run(capsys, "marker", "create", "--rows", "3", "--cols", "5", "--square-mm", "30",
                         "--out", str(tmp_path / "m"), "--offset", "10", "--json")
    assert code == 0 and err == ""
    info = json.loads(out)
    assert info["pages"] == 1 and info["marker"]["saddle_points"] == 24
    lay = load_layout(tmp_path / "m.json")
    assert (lay.rows, lay.cols, lay.square_mm, lay.offset) == (3, 5, 30.0, 10)
    assert len(pdfium.PdfDocument(tmp_path / "m.pdf")) == 1


def test_create_rotated_on_a_custom_page_and_tiled(tmp_path, capsys):
    code, out, _ = run(capsys, "marker", "create", "--rows", "6", "--cols", "4", "--square-mm", "25.4",
                       "--layout", "rotated", "--page", "180x260mm", "--out", str(tmp_path / "r"))
    assert code == 0 and "1 sheet" in out and load_layout(tmp_path / "r.json").kind == "rotated"
    code, out, _ = run(capsys, "marker", "create", "--rows", "5", "--cols", "5", "--square-mm", "60",
                       "--page", "letter", "--out", str(tmp_path / "big"), "--json")
    info = json.loads(out)
    assert code == 0 and info["pages"] > 1
    assert len(pdfium.PdfDocument(tmp_path / "big.pdf")) == info["pages"]


BAD_CREATE = [
    (["--rows", "0", "--cols", "4", "--square-mm", "30"], "--rows"),
    (["--rows", "2", "--cols", "-1", "--square-mm", "30"], "--cols"),
    (["--rows", "2", "--cols", "2", "--square-mm", "0"], "--square-mm"),
    (["--rows", "2", "--cols", "2", "--square-mm", "-5"], "--square-mm"),
    (["--rows", "2", "--cols", "2", "--square-mm", "30", "--bits", "15"], "--bits"),
    (["--rows", "2", "--cols", "2", "--square-mm", "30", "--bits", "9", "--crc-bits", "10"], "--crc-bits"),
    (["--rows", "2", "--cols", "2", "--square-mm", "30", "--page", "b5"], "--page"),
    (["--rows", "2", "--cols", "2", "--square-mm", "30", "--page", "50x50mm"], "--page"),
    (["--rows", "20", "--cols", "20", "--square-mm", "100"], "sheets"),
    (["--rows", "30", "--cols", "30", "--square-mm", "10"], "available"),
]


@pytest.mark.parametrize("args,needle", BAD_CREATE)
def test_create_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys, args, needle):
    code, out, err = run(capsys, "marker", "create", *args, "--out", str(tmp_path / "x"))
    assert code == 2 and out == ""
    assert err.startswith("workbench: error: ") and err.count("\n") == 1 and needle in err
    assert list(tmp_path.iterdir()) == []


def test_create_refuses_to_overwrite_without_force(tmp_path, capsys):
    argv = ["marker", "create", "--rows", "2", "--cols", "2", "--square-mm", "30", "--out", str(tmp_path / "m")]
    assert run(capsys, *argv)[0] == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = run(capsys, *argv[:-4], "--square-mm", "40", "--out", str(tmp_path / "m"))
    assert code == 2 and "--force" in err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    # only the JSON exists: still nothing written, the PDF is not created
    (tmp_path / "m.pdf").unlink()
    code, _, err = run(capsys, *argv)
    assert code == 2 and "m.json already exists" in err and not (tmp_path / "m.pdf").exists()
    assert run(capsys, *argv, "--force")[0] == 0 and (tmp_path / "m.pdf").exists()


def test_fit_lists_candidates_and_writes_the_recommendation(tmp_path, capsys):
    cam = save_camera(paper_camera(), tmp_path / "cam.yaml")
    code, out, err = run(capsys, "marker", "fit", "--manipulator-width-mm", "273.6", "--camera", str(cam),
                         "--max-depth-m", "9", "--out", str(tmp_path / "fit"), "--json")
    assert code == 0, err
    res = json.loads(out)
    rec = res["recommended"]
    assert (rec["rows"], rec["square_mm"], rec["dot_mm"], rec["plate_width_mm"]) == (4, 45.6, 5.7, 273.6)
    assert rec["px_per_dot"] == pytest.approx(3172.2 * 5.7 / 9000)
    assert rec["max_decode_depth_m"] == pytest.approx(3172.2 * 5.7 / 1500)
    assert [c["rows"] for c in res["candidates"]] == [2, 3, 4, 5, 6] and res["min_px_per_dot"] == 1.5
    assert rec["predicted"]["unknown_terms"] == ["camera"] and "covariance" in res["camera_note"]
    assert load_layout(tmp_path / "fit.json").square_mm == 45.6 and (tmp_path / "fit.pdf").exists()
    code, out, _ = run(capsys, "marker", "fit", "--manipulator-width-mm", "300", "--margin-mm", "20")
    assert code == 0 and "recommended 4 x 4" in out and "<- recommended" in out
    code, out, _ = run(capsys, "marker", "fit", "--manipulator-width-mm", "273.6", "--camera", str(cam),
                       "--max-depth-m", "9")
    assert code == 0 and "sigma" in out and "camera term of every sigma is unknown" in out


@pytest.mark.parametrize("args,needle", [
    (["--manipulator-width-mm", "0"], "--manipulator-width-mm"),
    (["--manipulator-width-mm", "200", "--margin-mm", "100"], "--margin-mm"),
    (["--manipulator-width-mm", "200", "--max-depth-m", "5"], "--camera"),
    (["--manipulator-width-mm", "200", "--camera", "nope.yaml", "--max-depth-m", "5"], "nope.yaml"),
    (["--manipulator-width-mm", "200", "--min-px-per-dot", "-1"], "--min-px-per-dot"),
    (["--manipulator-width-mm", "200", "--out", "X", "--page", "tabloid"], "--page"),
])
def test_fit_bad_input(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "marker", "fit", *args)
    assert code == 2 and err.count("\n") == 1 and needle in err
    assert list(tmp_path.iterdir()) == []


def test_import_export_and_info_round_trip(caltag_ref, tmp_path, capsys):
    out_json = tmp_path / "o.json"
    code, _, err = run(capsys, "marker", "import-mat", str(caltag_ref / "output.mat"), "--scale-unit", "in",
                       "--out", str(out_json))
    assert code == 0, err
    code, out, _ = run(capsys, "marker", "info", str(out_json), "--json")
    info = json.loads(out)
    assert (info["rows"], info["cols"], info["square_mm"], info["saddle_points"]) == (8, 4, 25.4, 45)
    ref = scipy.io.loadmat(caltag_ref / "output.mat")
    assert np.array_equal(info["ids_top_row_first"], ref["ID"])
    assert run(capsys, "marker", "export-mat", str(out_json), str(tmp_path / "o.mat"))[0] == 0
    back = scipy.io.loadmat(tmp_path / "o.mat")
    for key in ("CODE", "ID", "resPattern", "idBits", "crcBits", "layout", "minHamming"):
        assert np.array_equal(back[key], ref[key]), key
    code, out, _ = run(capsys, "marker", "info", str(caltag_ref / "rotated-6x4.mat"))
    assert code == 0 and "rotated layout, 6 x 4" in out and "square 25.4 mm" in out


def test_mat_bad_input(caltag_ref, tmp_path, capsys):
    scipy.io.savemat(tmp_path / "fields.mat", {"CODE": np.ones((2, 2))})
    (tmp_path / "text.mat").write_text("not a mat file")
    ref = scipy.io.loadmat(caltag_ref / "output.mat")
    scipy.io.savemat(tmp_path / "kind.mat", {**{k: v for k, v in ref.items() if not k.startswith("__")},
                                             "layout": np.array([[3]], dtype=np.uint8)})
    cases = [
        (["import-mat", str(tmp_path / "fields.mat"), "--square-mm", "30", "--out", str(tmp_path / "a.json")],
         "missing field"),
        (["import-mat", str(tmp_path / "text.mat"), "--square-mm", "30", "--out", str(tmp_path / "a.json")],
         "not a MATLAB"),
        (["import-mat", str(caltag_ref / "output.mat"), "--square-mm", "-2", "--out", str(tmp_path / "a.json")],
         "--square-mm"),
        (["export-mat", str(tmp_path / "missing.json"), str(tmp_path / "a.mat")], "missing.json"),
        (["export-mat", str(tmp_path / "text.mat"), str(tmp_path / "a.mat")], "layout .json"),
        (["info", str(tmp_path / "fields.mat")], "missing field"),
        (["info", str(tmp_path / "kind.mat")], "layout 3 is unknown"),
        (["import-mat", str(tmp_path / "kind.mat"), "--scale-unit", "in", "--out", str(tmp_path / "a.json")],
         "layout 3"),
        (["info", str(tmp_path / "nope.json")], "no such layout file"),
    ]
    for args, needle in cases:
        code, _, err = run(capsys, "marker", *args)
        assert code == 2 and err.count("\n") == 1 and needle in err, (args, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fields.mat", "kind.mat", "text.mat"]
    existing = tmp_path / "fields.mat"
    code, _, err = run(capsys, "marker", "import-mat", str(caltag_ref / "output.mat"), "--scale-unit", "in",
                       "--out", str(existing))
    assert code == 2 and "--force" in err
    with pytest.raises(SystemExit) as exc:  # neither --square-mm nor --scale-unit: argparse usage error
        main(["marker", "import-mat", str(caltag_ref / "output.mat"), "--out", str(tmp_path / "b.json")])
    assert exc.value.code == 2


@pytest.mark.parametrize("sub", ["create", "fit", "import-mat", "export-mat", "info"])
def test_every_help_has_an_example(capsys, sub):
    with pytest.raises(SystemExit):
        main(["marker", sub, "--help"])
    assert "example:\n  workbench marker " + sub in capsys.readouterr().out


def test_fit_never_rounds_a_maximum_depth_up_to_the_required_one(capsys):
    """The guide's `marker fit --manipulator-width-mm 300 --margin-mm 20 --camera paper-2021.yaml
    --max-depth-m 11` printed the 3 x 3 grid's maximum decode depth as 13.75 m, the required
    11 m x 1.25 = 13.75 m, and recommended the 2 x 2: the 3 x 3 reaches 13.746 m, just short. A
    range is now shown rounded down, so a grid shown as reaching the depth does reach it."""
    assert main(["marker", "fit", "--manipulator-width-mm", "300", "--margin-mm", "20", "--camera",
                 str(ROOT / "calib_data" / "paper-2021.yaml"), "--max-depth-m", "11"]) == 0
    rows = {line.split()[0] + line.split()[1]: line.split() for line in capsys.readouterr().out.splitlines()
            if line.lstrip()[:1].isdigit()}
    assert rows["3x3"][8] == "13.74" and rows["2x2"][8] == "17.18" and rows["2x2"][-2] == "<-"
