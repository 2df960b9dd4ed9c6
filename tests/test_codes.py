import numpy as np
import pytest
import scipy.io

from workbench.caltag.codes import CodeSpec, code_set, code_to_grid, decode_grid, grid_to_code, make_code
from workbench.errors import UserError


def test_default_code_set_matches_original():
    cs = code_set()
    assert len(cs) == 692
    assert cs.ids[:12].tolist() == [3, 5, 6, 7, 9, 10, 11, 12, 13, 14, 15, 17]


def test_crc_of_id_3_is_original_code_197():
    assert make_code([3], 6).tolist() == [197]


def test_8x4_pattern_equals_output_mat(caltag_ref):
    mat = scipy.io.loadmat(caltag_ref / "output.mat")
    ids, codes = code_set().take(32)
    # the .mat stores the top printed row first; IDs are assigned bottom row first
    assert np.array_equal(ids.reshape(8, 4)[::-1], mat["ID"])
    assert np.array_equal(codes.reshape(8, 4)[::-1], mat["CODE"])


def test_bit_placement_bit0_bottom_right_msb_top_left():
    grid = code_to_grid(1, 4)
    assert grid[3, 3] == 1 and grid.sum() == 1
    grid = code_to_grid(1 << 15, 4)
    assert grid[0, 0] == 1 and grid.sum() == 1
    assert grid_to_code(code_to_grid(2278, 4)) == 2278


@pytest.mark.parametrize("quarter_turns", [0, 1, 2, 3])
def test_decode_finds_rotation_and_id(quarter_turns):
    cs = code_set()
    printed = code_to_grid(cs.codes[10], 4)
    seen = np.rot90(printed, -quarter_turns)
    readings = decode_grid(seen, cs)
    assert len(readings) == 1
    assert readings[0].id == cs.ids[10] and readings[0].rotation == quarter_turns % 4
    assert np.array_equal(np.rot90(seen, readings[0].rotation), printed)


def test_decode_reports_hamming_distance_of_a_flipped_bit():
    cs = code_set()
    grid = code_to_grid(cs.codes[0], 4)
    grid[1, 2] ^= 1
    assert decode_grid(grid, cs) == []
    near = decode_grid(grid, cs, max_hamming=1)
    assert near and near[0].hamming == 1


def test_no_code_is_close_to_a_rotation_of_another():
    cs = code_set()
    from workbench.caltag.codes import rotate_codes
    for q in (1, 2, 3):
        rot = rotate_codes(cs.codes, 4, q)
        dist = np.array([[bin(a ^ b).count("1") for b in cs.codes[:80]] for a in rot[:80]])
        assert dist.min() >= 2


def test_other_bit_counts_build():
    assert len(code_set(CodeSpec(25, 8, 2))) > 1000
    assert len(code_set(CodeSpec(9, 4, 1))) > 0


@pytest.mark.parametrize("bits,crc", [(15, 6), (16, 16), (16, 9)])
def test_bad_specs_are_user_errors(bits, crc):
    with pytest.raises(UserError):
        CodeSpec(bits, crc, 2)


def test_too_many_markers_says_how_many_are_available():
    with pytest.raises(UserError, match="only 2 are available"):
        code_set().take(5, offset=690)
