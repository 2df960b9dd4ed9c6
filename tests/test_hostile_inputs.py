"""Property: whatever is in a user's file, the command that reads it ends in exit 0 with sane
values or in one line naming the file with exit 2 - never a traceback, a hang, a crash or an
impossible value (issue 10). Readers: camera YAML, layout JSON, .mat pattern, images (detect and
pose), session.toml, ground_truth.csv, a run session's results/points/summary, and the option
values of `camera from-values` and `marker create`.

hypothesis drives the mutations of ``tests/hostile.py`` (through a ``Random`` it controls, so a
failure shrinks and replays); the suite runs a few hundred cases, derandomized so that `make
test` is reproducible. ``benchmarks/bench_fuzz.py`` runs the same generators over 10 000 seeds.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hostile

#: cases per reader in the suite (the session readers rerun a session: fewer, they cost more)
EXAMPLES = {"camera": 40, "layout": 40, "mat": 40, "image": 40, "pose": 25, "session_toml": 15,
            "ground_truth": 15, "results": 15, "camera_args": 30, "marker_args": 30}


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    return hostile.make_bases(tmp_path_factory.mktemp("bases"))


@pytest.mark.parametrize("kind", hostile.KINDS)
def test_reader_never_tracebacks_hangs_or_accepts_the_impossible(kind, bases, tmp_path_factory):
    scratch = tmp_path_factory.mktemp("case") / kind

    @settings(max_examples=EXAMPLES[kind], deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(rng=st.randoms(use_true_random=False))
    def check(rng: random.Random) -> None:
        case = hostile.make_case(kind, rng, bases, scratch)
        outcome = hostile.run_case(case, timeout_s=30.0)
        assert outcome.status in ("ok", "error"), f"{outcome.status}: {outcome.detail}\n{case.argv}"

    check()


def test_the_judge_fails_what_it_must():
    """The judge itself: a traceback line, two error lines, an error naming no file and an
    accepted NaN are each caught (a fuzz that cannot fail proves nothing)."""
    case = hostile.Case("camera", ["camera", "info", "c.yaml", "--json"], ("c.yaml",), hostile._camera_json)
    assert hostile.judge(case, 2, "", "workbench: error: c.yaml: camera_matrix: missing\n").status == "error"
    assert hostile.judge(case, 2, "", "Traceback (most recent call last):\n  boom\n").status == "traceback"
    assert hostile.judge(case, 2, "", "workbench: error: a\nworkbench: error: b\n").status == "wrong"
    assert hostile.judge(case, 2, "", "workbench: error: something failed\n").status == "wrong"
    assert hostile.judge(case, 1, "", "").status == "wrong"
    nan_camera = ('{"image_width": 320, "image_height": 240, "camera_matrix": [[NaN, 0, 1], [0, 1, 1], [0, 0, 1]]}')
    assert hostile.judge(case, 0, nan_camera, "").status == "wrong"
    good = '{"image_width": 320, "image_height": 240, "camera_matrix": [[400, 0, 1], [0, 400, 1], [0, 0, 1]]}'
    assert hostile.judge(case, 0, good, "").status == "ok"
