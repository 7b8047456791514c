"""Issue 13 item 3: the ORB dump parser (``parse_plain_table``) gives what ``parse_ragged`` gives.

The fast path parses plain decimal tables in one C pass; everything else goes to ``parse_ragged``. Values
must agree bit for bit (both round correctly, as ``float`` does), and so must the line structure and every
error message for a bad line.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from stages.errors import InputFileError
from stages.io.orbslam import read_orbslam_map_points
from stages.io.text import parse_plain_table, parse_ragged


def _same(data: bytes) -> tuple:
    """Both parsers on ``data``: their results (equal, bitwise), or their errors (equal)."""
    outcomes = []
    for parse in (parse_ragged, parse_plain_table):
        try:
            outcomes.append(parse(data, "dump.txt"))
        except InputFileError as exc:
            outcomes.append(str(exc))
    fast, slow = outcomes[1], outcomes[0]
    if isinstance(slow, str):
        assert fast == slow
        return slow
    assert [a.dtype for a in fast] == [a.dtype for a in slow]
    assert [a.tobytes() for a in fast] == [a.tobytes() for a in slow]
    return slow


def _random_decimals(n: int, seed: int) -> list[str]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        digits = str(rng.integers(0, 10 ** int(rng.integers(1, 19))))
        form = rng.integers(0, 4)
        if form == 0:
            out.append(f"{digits}e{rng.integers(-340, 320)}")  # overflow to inf, underflow to 0, subnormals
        elif form == 1:
            cut = int(rng.integers(0, len(digits) + 1))
            out.append(("-" if rng.random() < 0.5 else "+") + digits[:cut] + "." + digits[cut:])
        elif form == 2:
            out.append(repr(float(rng.standard_normal() * 10.0 ** int(rng.integers(-300, 300)))))
        else:
            out.append(digits + "0" * int(rng.integers(0, 25)) + "." + digits)  # more digits than float64 keeps
    return out


def test_random_decimals_parse_bit_for_bit_like_float():
    tokens = _random_decimals(30_000, seed=3)
    rows = [" ".join(tokens[i:i + 1 + i % 9]) for i in range(0, len(tokens), 5)]
    data = ("\n".join(rows) + "\n").encode()
    values, counts, lines = _same(data)
    assert int(counts.sum()) == values.size
    reference = np.array([float(t) for row in rows for t in row.split()])
    assert values.tobytes() == reference.tobytes()
    assert np.isinf(values).any() and (values == 0).any()  # the extremes were exercised


@pytest.mark.parametrize("text", [
    b"1 2 3 4.5\n\n\n7 8 9\n",            # blank lines: line numbers skip them
    b"1 2 3\r\n4 5 6\r\n",                 # CRLF
    b"  1\t2 \x0b3\x0c 4\n 5 6 7   \n",    # every ASCII whitespace, leading and trailing
    b"1 2 3",                              # no final newline
    b"", b"\n\n", b"   \n \t\n",           # nothing
    b"-0.000000 +.5 5. 1E3 1e-3\n",        # signs, bare points, exponents
    b"1 2 3\n4 5 1_0\n",                   # (Python's float reads 1_0 as 10: so does the general parser)
])
def test_plain_tables_agree(text):
    _same(text)


@pytest.mark.parametrize("text, message", [
    (b"1 2 3\n4 five 6\n", "dump.txt:2: not a number: 'five'"),
    (b"1 2 3\n4 5 6 1e5-3\n", "dump.txt:2: not a number: '1e5-3'"),
    (b"1 2 3\n4 5 1..2\n", "dump.txt:2: not a number: '1..2'"),
    (b"1 2 3\n\n4 5 -\n", "dump.txt:3: not a number: '-'"),
    (b"1 2 3\n4 5 6e\n", "dump.txt:2: not a number: '6e'"),
    (b"1 2 3\n4 5 0x10\n", "dump.txt:2: not a number: '0x10'"),
])
def test_bad_tokens_name_their_line_as_before(text, message):
    assert _same(text) == message


@pytest.mark.parametrize("text", [b"# x y z t\n1 2 3 4\n# end\n5 6 7 8\n", b"1 2 nan 4\n", b"1 inf 3 4\n"])
def test_other_tables_take_the_general_parser(text):
    """Comments and words (nan, inf) leave the fast path: still the same result."""
    _same(text)


def test_orb_reader_errors_unchanged(tmp_path):
    """The reader's own checks, in their order, on the fast path's output."""
    path = tmp_path / "mp.txt"
    cases = [(b"1 2 3 10.0\n4 5\n", ":2: expected 'x y z t_1 ... t_k', found 2 numbers"),
             (b"1 2 3 10.0\n4 5 6 11.0", ":2: the file ends without a newline"),
             (b"1 2 3 10.0\n4 5 6 11.0 ", ":2: the file ends without a newline and it ends with a space"),
             (b"1.000 2.000 3.000 10.000\n4.000 5.000 6.000 11.0", ":2: the file ends without a newline and its "
                                                                   "last number 11.0 has 1 decimals"),
             (b"\n\n", ": no map points found (empty file?)")]
    for text, message in cases:
        path.write_bytes(text)
        with pytest.raises(InputFileError, match="^" + re.escape(f"{path}{message}")):
            read_orbslam_map_points(path)
    path.write_bytes(b"1 2 3 10.0 11.0\n4 5 6 11.0\n")
    points, obs_point, obs_time, lines = read_orbslam_map_points(path)
    assert points.tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]] and obs_point.tolist() == [0, 0, 1]
    assert obs_time.tolist() == [10.0, 11.0, 11.0] and lines.tolist() == [1, 2]
