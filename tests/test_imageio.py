"""The one image reader: any file name, 8/16-bit, grey/colour policy, one-line errors."""

import os

import cv2
import numpy as np
import pytest

from workbench.errors import UserError
from workbench.imageio import grey8, read_image, to_grey


def _write(path, img):
    ok, buf = cv2.imencode(".png", img)
    assert ok
    with open(path, "wb") as fh:
        fh.write(buf.tobytes())


def test_non_utf8_file_name_reads_and_is_named_in_errors(tmp_path):
    name = os.path.join(os.fsencode(tmp_path), b"a\xff.png")
    img = np.tile(np.arange(64, dtype=np.uint8), (32, 1))
    _write(name, img)
    assert np.array_equal(read_image(name), img)
    with open(name, "wb") as fh:
        fh.write(b"junk")
    with pytest.raises(UserError, match=r"a\\xff\.png: not a readable image"):
        read_image(name)


def test_sixteen_bit_and_colour_policy(tmp_path):
    deep = (np.arange(40 * 30, dtype=np.uint16).reshape(30, 40) * 50)
    _write(tmp_path / "deep.png", deep)
    got = read_image(tmp_path / "deep.png")
    assert got.dtype == np.uint16 and np.array_equal(got, deep)
    colour = np.zeros((10, 12, 3), np.uint8)
    colour[..., 2] = 200  # red in BGR
    _write(tmp_path / "c.png", colour)
    assert read_image(tmp_path / "c.png", "stored").shape == (10, 12, 3)
    grey = read_image(tmp_path / "c.png")
    assert grey.shape == (10, 12) and abs(int(grey[0, 0]) - round(0.299 * 200)) <= 1
    assert abs(float(to_grey(deep)[29, 39]) - deep[29, 39] / 65535) < 1e-6
    assert grey8(deep).dtype == np.uint8 and int(grey8(deep)[29, 39]) == round(deep[29, 39] / 257)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(UserError, match="no such image file; fix it"):
        read_image(tmp_path / "none.png", fix="fix it")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(UserError, match="empty.png: not a readable image"):
        read_image(tmp_path / "empty.png")


def test_lazy_grey_reads_exactly_what_to_grey_gives():
    """LazyGrey (the detector's float view of a large 8-bit frame) converts only what is read,
    and every read - slices, integer-array gathers, bilinear samples in and beyond the frame - is
    bit for bit what the whole float copy gives."""
    from workbench.caltag.saddle import sample
    from workbench.imageio import LazyGrey
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (301, 517), dtype=np.uint8)
    full, lazy = to_grey(frame), LazyGrey(frame)
    lazy._buf[:] = np.nan  # what is read unconverted shows
    crop = lazy[100:140, 200:300]
    assert np.array_equal(crop, full[100:140, 200:300])
    assert lazy._done.sum() == 4  # 2 x 2 tiles of 64 px hold that crop: nothing else converted
    ys, xs = rng.integers(0, 301, 50), rng.integers(0, 517, 50)
    assert np.array_equal(lazy[ys[:, None], xs[None, :]], full[ys[:, None], xs[None, :]])
    assert np.array_equal(lazy[::3, 5:9], full[::3, 5:9])
    x = rng.uniform(-20, 540, (7, 300))
    y = rng.uniform(-20, 320, (7, 300))
    x[0, :5] = np.nan
    assert np.array_equal(sample(lazy, x, y), sample(full, x, y), equal_nan=True)
    x_local, y_local = rng.uniform(250, 260, 40), rng.uniform(10, 12, 40)
    assert np.array_equal(sample(lazy, x_local, y_local), sample(full, x_local, y_local))
    with pytest.raises(ValueError):
        LazyGrey(full)


def test_lazy_grey_samples_at_tile_edges_read_converted_pixels():
    """remap reads both neighbours of a sample, the second even at weight 0: a sample on a tile's
    last pixel column (or row) reads the next tile's first one, which must be converted (an
    unconverted NaN would show), so the value is the whole image's."""
    from workbench.caltag.saddle import sample
    from workbench.imageio import LazyGrey
    frame = np.random.default_rng(5).integers(0, 256, (200, 300), dtype=np.uint8)
    t = LazyGrey.TILE
    x = np.array([t - 1.0, 2 * t - 0.5, 299.0, -0.004, 150.0])
    y = np.array([10.0, t - 1.0, 199.0, 130.0, 2 * t - 1.0])
    lazy = LazyGrey(frame)
    lazy._buf[:] = np.nan  # a pixel read before its tile is converted shows (even at weight 0)
    assert np.array_equal(sample(lazy, x, y), sample(to_grey(frame), x, y))


def test_a_folder_given_as_an_image_is_named_as_a_folder(tmp_path):
    """`workbench detect photos/` said "photos/: no such image file" although the folder exists."""
    with pytest.raises(UserError, match=r"is a folder, not an image; give the images in it"):
        read_image(tmp_path)


def test_a_png_cut_short_is_told_to_be_copied_again(tmp_path):
    """A half-copied frame (user6 walk-through): the fix is to copy it again, not to delete it
    (deleting a session frame shifts the frame indices ground_truth.csv refers to)."""
    path = tmp_path / "frame.png"
    _write(str(path), np.random.default_rng(1).integers(0, 255, (64, 64), dtype=np.uint8))
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(UserError, match=r"frame\.png: not a readable image \(empty, cut short .*copy it again"):
        read_image(path)
