"""Fingerprints of a run's inputs, so that no result outlives the inputs it came from.

Every ``results.csv`` row records ``frame_sha256`` (its frame's content) and ``setup_sha256``
(camera file, marker file and the options that change results); ``summary.json`` records them all
plus the ground truth and the hash of the ``results.csv`` it was computed from. A rerun re-runs the
rows whose fingerprints no longer match; the report refuses results whose inputs changed.

Hashes are the first 16 hex digits of SHA-256 (64 bits: change detection, not security).
Images are hashed by content; a video frame by the video file's content and its index.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

from workbench.errors import UserError

DIGITS = 16
_CHUNK = 1 << 20

#: The version of the computation behind a frame's result (detector, pose, the sigma terms). It is
#: part of every set-up fingerprint, so rows computed by an older workbench are re-run, not kept
#: and reported beside new ones. Bump it with any change that alters a pose or its sigma
#: (2026-12-24: the calibration covariance's design effect, the small-square depth allowance;
#: 2026-12-24.2: that allowance on the rig markers' own unrefined poses too; 2026-12-25: SQPnP's
#: start where IPPE returns NaN, which could leave a pose in its mirror solution).
RESULTS_MODEL = "2026-12-25"
MODEL_CHANGED = "the workbench version that computed them (results model)"


def sha_bytes(data: bytes) -> str:
    """The fingerprint of ``data``."""
    return hashlib.sha256(data).hexdigest()[:DIGITS]


def sha_file(path: str | Path) -> str:
    """The fingerprint of a file's content; UserError naming the file when it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while chunk := fh.read(_CHUNK):
                h.update(chunk)
    except OSError as exc:
        raise UserError(f"{path}: cannot read the file ({exc.strerror or exc}); check it exists and is readable")
    return h.hexdigest()[:DIGITS]


def sha_text(text: str) -> str:
    return sha_bytes(text.encode("utf-8", "surrogateescape"))


@dataclass(frozen=True)
class RecordedSetup:
    """Base of a frozen dataclass of what every frame's result depends on besides the frame:
    its fingerprint, its record (summary.json) and which inputs differ from a record, by the
    subclass's ``LABELS`` (field name: how the resume line names it)."""

    LABELS: ClassVar[dict[str, str]]

    def _fields(self) -> dict:
        return json.loads(json.dumps(asdict(self)))  # as JSON records them (a tuple is a list)

    @property
    def sha256(self) -> str:
        return sha_text(json.dumps(asdict(self), sort_keys=True))

    def to_dict(self) -> dict:
        return {**self._fields(), "sha256": self.sha256}

    def changed(self, recorded: dict) -> list[str]:
        """Names of the inputs that differ from ``recorded`` (an earlier :meth:`to_dict`)."""
        now = self._fields()
        return [label for key, label in self.LABELS.items() if recorded.get(key) != now[key]]


@dataclass(frozen=True)
class SetupFingerprint(RecordedSetup):
    """What every frame's result depends on besides the frame itself."""

    LABELS: ClassVar[dict[str, str]] = {
        "camera_sha256": "the camera file", "marker_sha256": "the marker file", "robust": "[pose] robust",
        "refine": "[pose] refine", "track": "tracking (run --no-track)", "results_model": MODEL_CHANGED}

    camera_sha256: str
    marker_sha256: str
    robust: bool
    refine: str
    track: bool = False  # points tracked from frame to frame (video sessions) instead of detected in each
    results_model: str = ""  # RESULTS_MODEL, given by setup_fingerprint


def setup_fingerprint(session, track: bool = False) -> SetupFingerprint:
    """The :class:`SetupFingerprint` of a loaded :class:`~workbench.sessions.session.Session`
    (``track``: whether its frames are tracked)."""
    cfg = session.config
    return SetupFingerprint(sha_file(cfg.camera_path), sha_file(cfg.marker_path), bool(cfg.robust), cfg.refine,
                            bool(track), RESULTS_MODEL)


def frame_fingerprints(frames) -> list[str]:
    """One fingerprint per frame of a :class:`~workbench.sessions.frames.FrameSource`."""
    if frames.kind == "images":
        return [sha_file(p) for p in frames.paths]
    video = sha_file(frames.video_path)
    return [sha_text(f"{video}#{i}") for i in range(len(frames))]


def frames_fingerprint(names: list[str], hashes: list[str]) -> str:
    """One fingerprint of the whole frame list (names and contents, in order)."""
    return sha_text("\n".join(f"{n}\t{h}" for n, h in zip(names, hashes)))


def truth_fingerprint(path: Path) -> str | None:
    """Fingerprint of the ground-truth file, None when there is none."""
    return sha_file(path) if Path(path).is_file() else None
