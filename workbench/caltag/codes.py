"""CALTag code sets (Atcheson, Heide & Heidrich 2010), bit for bit compatible with the original generator.

A code is ``(id << crc_bits) | crc(id)``: ``bits - crc_bits`` ID bits followed
by a CRC. The set keeps the codes whose count of 1 bits lies in
``[bits/4, 3*bits/4]`` and then, walking the list in order, lets each kept
code's three 90-degree rotations knock out every code (itself included)
closer than ``min_hamming`` bits, so that no code can be mistaken for a
rotation of another.

Bit grid convention (as printed, board frame): an ``n x n`` array indexed
``[i, j]`` with ``i`` the dot row counted from the *top* of the printed cell
and ``j`` the dot column from the left, i.e. image-like. Bit ``k`` (0 = least
significant) sits in dot row ``n-1 - k // n`` (rows bottom to top) and dot
column ``n-1 - k % n`` (each row right to left): bit 0 is the bottom-right
dot, the most significant bit the top-left. Bit value 1 is printed white.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from workbench.errors import UserError

#: Generator polynomials of the original, without the implicit x^crc_bits term.
CRC_POLYNOMIALS = {4: 0x3, 5: 0x15, 6: 0x03, 7: 0x09, 8: 0x07, 10: 0x233, 11: 0x385, 12: 0x80F}

SUPPORTED_BITS = (9, 16, 25, 36)
# Candidate IDs examined at most. The knock-out walk only ever removes codes
# close to a rotation of an *earlier* kept code, so the codes found among the
# first 2^18 IDs are exactly the start of the full set (36-bit sets are cut).
MAX_ID_BITS = 18


@dataclass(frozen=True)
class CodeSpec:
    """Options of a CALTag code set (the original's defaults)."""

    bits: int = 16
    crc_bits: int = 6
    min_hamming: int = 2

    def __post_init__(self):
        validate_spec(self.bits, self.crc_bits, self.min_hamming)

    @property
    def id_bits(self) -> int:
        return self.bits - self.crc_bits

    @property
    def side(self) -> int:
        """Dots per side of the code grid (4 for 16 bits)."""
        return int(round(self.bits ** 0.5))


def validate_spec(bits: int, crc_bits: int, min_hamming: int) -> None:
    """Raise :class:`UserError` for a code spec the generator cannot make."""
    if bits not in SUPPORTED_BITS:
        raise UserError(f"--bits must be a square number among {', '.join(map(str, SUPPORTED_BITS))} (got {bits})")
    if crc_bits not in CRC_POLYNOMIALS:
        raise UserError(f"--crc-bits must be one of {sorted(CRC_POLYNOMIALS)} (got {crc_bits})")
    if crc_bits >= bits:
        raise UserError(f"--crc-bits ({crc_bits}) must be smaller than --bits ({bits})")
    if not 1 <= min_hamming <= 4:
        raise UserError(f"--min-hamming must be between 1 and 4 (got {min_hamming})")



def crc_remainder(ids: np.ndarray, crc_bits: int) -> np.ndarray:
    """CRC of each ID: remainder of ``id * x^crc_bits`` modulo the generator polynomial."""
    poly = CRC_POLYNOMIALS[crc_bits] | (1 << crc_bits)
    value = np.asarray(ids, dtype=np.int64) << crc_bits
    top = int(value.max()).bit_length() if value.size else 0
    for shift in range(top - 1, crc_bits - 1, -1):
        has_bit = (value >> shift) & 1
        value = value ^ (has_bit * (poly << (shift - crc_bits)))
    return value


def make_code(ids, crc_bits: int) -> np.ndarray:
    """Full code words ``(id << crc_bits) | crc(id)``."""
    ids = np.asarray(ids, dtype=np.int64)
    return (ids << crc_bits) | crc_remainder(ids, crc_bits)


def code_to_grid(codes, side: int) -> np.ndarray:
    """Bit grids (``..., side, side``, uint8) of code words, printed orientation."""
    codes = np.asarray(codes, dtype=np.int64)
    k = np.arange(side * side)
    bits = (codes[..., None] >> k) & 1  # bit k
    grid = np.zeros(codes.shape + (side, side), dtype=np.uint8)
    grid[..., side - 1 - k // side, side - 1 - k % side] = bits
    return grid


def grid_to_code(grid) -> np.ndarray:
    """Inverse of :func:`code_to_grid` (accepts ``..., side, side`` arrays)."""
    grid = np.asarray(grid).astype(np.int64)
    side = grid.shape[-1]
    k = np.arange(side * side)
    bits = grid[..., side - 1 - k // side, side - 1 - k % side]
    return (bits << k).sum(axis=-1)


def rotate_codes(codes, side: int, quarter_turns: int) -> np.ndarray:
    """Codes read after turning the printed grid counter-clockwise by 90° x n."""
    return grid_to_code(np.rot90(code_to_grid(codes, side), quarter_turns, axes=(-2, -1)))


def _popcount(x) -> np.ndarray:
    """Number of 1 bits of each (non-negative, < 2^63) integer."""
    x = np.asarray(x, dtype=np.uint64)
    count = np.zeros(x.shape, dtype=np.int64)
    for shift in range(0, 64, 8):
        count += _BYTE_POPCOUNT[((x >> np.uint64(shift)) & np.uint64(0xFF)).astype(np.intp)]
    return count


_BYTE_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.int64)


def _flip_masks(bits: int, max_flips: int) -> list[int]:
    """Every word of ``bits`` bits with at most ``max_flips`` ones (XOR masks)."""
    from itertools import combinations
    masks = [0]
    for k in range(1, max_flips + 1):
        masks += [sum(1 << b for b in combo) for combo in combinations(range(bits), k)]
    return masks


@dataclass(frozen=True)
class CodeSet:
    """The valid IDs and code words of a spec, in generator order."""

    spec: CodeSpec
    ids: np.ndarray
    codes: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def take(self, count: int, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The ``count`` IDs and codes from position ``offset`` on, or a clear error."""
        if offset < 0:
            raise UserError(f"--offset must be >= 0 (got {offset})")
        available = len(self) - offset
        if count > available:
            raise UserError(
                f"the {self.spec.bits}-bit code set with {self.spec.crc_bits} CRC bits and min Hamming "
                f"{self.spec.min_hamming} holds {len(self)} codes; from offset {offset} only "
                f"{max(available, 0)} are available but {count} markers were asked for"
            )
        return self.ids[offset:offset + count], self.codes[offset:offset + count]


@lru_cache(maxsize=16)
def code_set(spec: CodeSpec = CodeSpec()) -> CodeSet:
    """Build the code set of ``spec`` exactly as the original generator does."""
    side = spec.side
    ids = np.arange(1 << min(spec.id_bits, MAX_ID_BITS), dtype=np.int64)
    codes = make_code(ids, spec.crc_bits)
    ones = _popcount(codes)
    keep = (ones >= spec.bits / 4) & (ones <= 3 * spec.bits / 4)
    ids, codes = ids[keep], codes[keep]
    alive = np.ones(len(codes), dtype=bool)
    rotations = np.stack([rotate_codes(codes, side, q) for q in (1, 2, 3)], axis=1).tolist()
    index = {c: i for i, c in enumerate(codes.tolist())}
    masks = _flip_masks(spec.bits, spec.min_hamming - 1)
    for i, rots in enumerate(rotations):
        if not alive[i]:
            continue
        for word in rots:
            for m in masks:
                j = index.get(word ^ m)
                if j is not None:
                    alive[j] = False
    return CodeSet(spec, ids[alive], codes[alive])


@dataclass(frozen=True)
class Decoded:
    """One reading of a sampled bit grid: ``rotation`` quarter turns (counter-
    clockwise) bring the sampled grid to the printed orientation."""

    rotation: int
    id: int
    code: int
    hamming: int


def decode_grid(grid, codeset: CodeSet, max_hamming: int = 0) -> list[Decoded]:
    """Readings of a sampled ``side x side`` bit grid, best first.

    For each of the four rotations, the nearest code of the set and its Hamming
    distance; readings farther than ``max_hamming`` are dropped. With the
    default 0 only exact codes pass (the CRC check of the original detector).
    """
    grid = np.asarray(grid)
    readings = []
    for q in range(4):
        word = int(grid_to_code(np.rot90(grid, q)))
        dist = _popcount(codeset.codes ^ word)
        best = int(np.argmin(dist))
        if dist[best] <= max_hamming:
            readings.append(Decoded(q, int(codeset.ids[best]), int(codeset.codes[best]), int(dist[best])))
    readings.sort(key=lambda d: d.hamming)
    return readings
