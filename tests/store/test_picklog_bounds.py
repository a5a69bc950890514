"""Pick logs read in blocks with stated bounds: lines as ``bytes.splitlines`` splits them, a cap per
line and per log, regular files only, every kept number finite and within 64 bits."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from store import picklog
from store.errors import NotFoundError
from store.picklog import (
    PickLogError,
    PickLogRefused,
    check_pick_log,
    open_pick_log,
    parse_line,
    read_lines,
    read_pick_log,
)

GOOD = {"scene": "a.tif", "candidate_id": "00000000000000ab", "outcome": "success"}


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([b"a", b"bb", b"\r", b"\n", b"\r\n", b"x" * 7]), max_size=30), st.integers(1, 9))
def test_lines_are_split_as_splitlines_splits_them_in_any_block_size(parts, block):
    data = b"".join(parts)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(picklog, "BLOCK_BYTES", block)
        patch.setattr(picklog, "MAX_LINE_BYTES", 6)
        got = list(read_lines(io.BytesIO(data), "log"))
        cut = list(read_lines(io.BytesIO(data + b"tail\n"), "log", end=len(data)))
    want = [line if len(line) <= 6 else None for line in data.splitlines()]
    assert got == want and cut == want


def test_a_line_over_the_cap_is_one_bad_line_and_the_next_line_is_read(tmp_path):
    path = tmp_path / "log.jsonl"
    long = json.dumps({**GOOD, "note": "x" * picklog.MAX_LINE_BYTES})
    path.write_text(json.dumps(GOOD) + "\n" + long + "\n" + json.dumps(GOOD) + "\n")
    with open_pick_log(path) as fh:
        good, bad = picklog.check_lines(read_lines(fh, str(path)), str(path))
    assert [n for n, _ in good] == [1, 3]
    assert [str(e) for e in bad] == [f"{path}:2: longer than 65,536 bytes, the most a pick-log line may have"]


def test_a_log_over_the_line_cap_is_refused_whole(tmp_path, monkeypatch):
    monkeypatch.setattr(picklog, "MAX_LOG_LINES", 3)
    path = tmp_path / "log.jsonl"
    path.write_text("\n".join(json.dumps(GOOD) for _ in range(4)))
    with pytest.raises(PickLogRefused, match=r"log\.jsonl: more than the 3 lines binpick reads from one pick log"):
        read_pick_log(path)


def test_folders_fifos_devices_and_missing_files_are_refused_before_reading(tmp_path):
    fifo = tmp_path / "fifo.jsonl"
    os.mkfifo(fifo)
    for path, problem in ((tmp_path, "is a folder"), (fifo, "is a FIFO"), (Path("/dev/zero"), "is a device")):
        with pytest.raises(PickLogRefused, match=problem):
            open_pick_log(path)
        with pytest.raises(PickLogRefused, match=problem):
            check_pick_log(path)
    with pytest.raises(NotFoundError, match="no such pick log"):
        open_pick_log(tmp_path / "none.jsonl")
    check_pick_log(Path(__file__))  # a regular file: nothing to say


@pytest.mark.parametrize(
    ("text", "field", "problem"),
    [
        ('"size": 1e400', "size", "1e400 is not a finite number"),
        ('"size": -1e400', "size", "-1e400 is not a finite number"),
        ('"meta": {"sizes": [1, 2e999]}', "meta.sizes[1]", "2e999 is not a finite number"),
        ('"count": ' + "7" * 5000, "count", "an integer of 5,000 digits is outside the 64-bit integer range"),
        ('"count": 9223372036854775808', "count", "9223372036854775808 is outside the 64-bit integer range"),
        ('"attempt": 99999999999999999999', "attempt", "99999999999999999999 is outside the 64-bit"),
        ('"width_m": 1e400', "width_m", "1e400 is not a finite number"),
    ],
)
def test_a_kept_number_out_of_range_is_one_error_naming_the_line_and_the_key(text, field, problem):
    line = json.dumps(GOOD)[:-1] + ", " + text + "}"
    with pytest.raises(PickLogError) as caught:
        parse_line(line, 3, "log.jsonl")
    assert caught.value.field == field and str(caught.value).startswith(f"log.jsonl:3: {field}: {problem}")


def test_numbers_at_the_bounds_are_kept():
    line = json.dumps({**GOOD, "big": 2**63 - 1, "small": -(2**63) + 1, "huge": 1.7e308, "tiny": 5e-324})
    record = parse_line(line, 1, "log")
    assert record is not None and record.extra == {
        "big": 2**63 - 1,
        "small": -(2**63) + 1,
        "huge": 1.7e308,
        "tiny": 5e-324,
    }
