"""Inputs that are not what they claim: FIFOs, devices, huge or sparse files behind symlinks,
archives that add up, JSON/YAML sidecars that are garbage, nested too deeply or mistyped, file
names with control characters. Each is one line naming the file, exit 2, nothing written, and
peak memory stays under 1 GB."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli.main import main as binpick
from store.errors import SceneFormatError, printable
from store.read import find_scenes, read_scene
from store.readers import ensenso, ensenso_json, sidecar
from tests.annotator.synthetic import box_scene
from tests.conftest import ENSENSO_ZIP, require_real

ROOT = Path(__file__).resolve().parents[2]
BASE = "13126031178767_150457"
GB = 1024**3


def inspect_line(capsys, path: Path) -> str:
    """``binpick inspect PATH``: asserts exit 2 and one line on stderr, no traceback; returns that line."""
    capsys.readouterr()
    assert binpick(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def peak_rss_of_inspect(path: Path) -> tuple[int, str]:
    """(peak resident memory in bytes, stderr) of ``binpick inspect PATH`` in a fresh process.

    The peak is the process's own ``VmHWM`` (reset by exec), not ``ru_maxrss``, which Linux
    carries over from the forked copy of this (large) test process."""
    code = (
        "import sys\nfrom cli.main import main\nrc = main(['inspect', sys.argv[1]])\n"
        "hwm = [line for line in open('/proc/self/status') if line.startswith('VmHWM:')][0]\n"
        "print(int(hwm.split()[1]) * 1024)\nsys.exit(rc)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(path)], cwd=ROOT, capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 2, done.stderr
    return int(done.stdout.split()[-1]), done.stderr


def write_depth_tiff(path: Path) -> Path:
    """A one-channel float32 depth TIFF (metres) with no camera: its intrinsics need a sidecar."""
    tifffile.imwrite(path, box_scene(0).depth.astype("float32"))
    return path


def depth_tiff_with_sidecar(folder: Path, sidecar_bytes: bytes, suffix: str = ".json") -> Path:
    """A one-channel depth TIFF whose intrinsics must come from the sidecar ``sidecar_bytes``."""
    path = write_depth_tiff(folder / "scene.tif")
    (folder / f"scene{suffix}").write_bytes(sidecar_bytes)
    return path


# --- files that are not files ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["bin.tif", "bin.png", "bin.zip", "bin.pcd"])
def test_a_fifo_named_like_a_scene_is_refused_without_blocking(tmp_path, capsys, name):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    assert "is a FIFO, not a regular file" in inspect_line(capsys, fifo)
    assert find_scenes(tmp_path) == [fifo]  # listed without being opened, then refused when read


def test_a_symlink_to_a_device_is_refused(tmp_path, capsys):
    link = tmp_path / "zero.tif"
    link.symlink_to("/dev/zero")
    assert "zero.tif: is a device" in inspect_line(capsys, link)


@pytest.mark.slow
def test_a_symlink_to_a_huge_sparse_file_is_refused_by_its_size_in_little_memory(tmp_path):
    target = tmp_path / "sparse.raw"
    with open(target, "wb") as fh:
        fh.truncate(2 * GB)
    link = tmp_path / "big.tif"
    link.symlink_to(target)
    peak, err = peak_rss_of_inspect(link)
    assert "big.tif: 2,147,483,648 bytes, more than" in err
    assert peak < GB


@pytest.mark.slow
@pytest.mark.real_data
def test_an_archive_whose_members_add_up_is_refused_in_little_memory(tmp_path):
    """Each member stays under the per-member cap; together they pass the archive's."""
    with zipfile.ZipFile(require_real(ENSENSO_ZIP)) as real:
        calib = real.read(f"{BASE}_calib.json")
    path = tmp_path / "bomb.zip"
    big = 200 * 1024 * 1024  # each under MAX_MEMBER_BYTES, two of them over MAX_ARCHIVE_BYTES
    assert big < ensenso.MAX_MEMBER_BYTES < 2 * big and 2 * big > ensenso.MAX_ARCHIVE_BYTES
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(f"{BASE}_calib.json", calib)
        for side in ("left", "right"):
            with archive.open(f"{BASE}_{side}.png", "w", force_zip64=True) as member:
                for _ in range(big // 2**20):
                    member.write(bytes(2**20))
    assert path.stat().st_size < 2 * 2**20
    peak, err = peak_rss_of_inspect(path)
    assert "members add up to more than" in err and "bomb.zip" in err
    assert peak < GB


def test_a_json_member_over_its_cap_is_refused_before_it_is_read(tmp_path, capsys):
    path = tmp_path / "big-json.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(f"{BASE}_calib.json", b" " * (ensenso_json.MAX_JSON_BYTES + 1))
        archive.writestr(f"{BASE}_left.png", b"x")
        archive.writestr(f"{BASE}_right.png", b"x")
    assert "too large" in inspect_line(capsys, path)


# --- sidecars ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b'{"fx": "\xff\xfe"}', "not valid JSON"),
        (b'{"fx": 500, "fy": 500, "cx": 4, "cy": 3', "not valid JSON"),
        (b"[1, 2]", "expected a JSON object"),
    ],
)
def test_a_broken_json_sidecar_is_one_line_naming_it(tmp_path, capsys, content, problem):
    scene = depth_tiff_with_sidecar(tmp_path, content)
    line = inspect_line(capsys, scene)
    assert "scene.json" in line and problem in line


def test_a_garbage_yaml_sidecar_is_one_line_naming_it_and_the_line(tmp_path, capsys):
    scene = depth_tiff_with_sidecar(tmp_path, b"garbage: [ {{{ : :\n\x00\x01", suffix=".yaml")
    line = inspect_line(capsys, scene)
    assert "scene.yaml: not a readable YAML file (line 1:" in line


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    data=st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
        lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
        max_leaves=20,
    ),
    keys=st.fixed_dictionaries(
        {},
        optional={
            k: st.one_of(
                st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=4), st.lists(st.floats())
            )
            for k in ("fx", "fy", "cx", "cy", "width", "height", "depth_scale_m", "T_world_camera", "pixel_size_m")
        },
    ),
)
def test_fuzzed_json_sidecars_never_raise_anything_but_a_scene_format_error(tmp_path, data, keys):
    path = tmp_path / "fuzz.json"
    for document in (data, {**keys, "extra": data}):
        path.write_text(json.dumps(document))
        try:
            sidecar.load(path)
        except SceneFormatError as error:
            assert str(path) in str(error) and "\n" not in str(error)


# --- Ensenso camera JSON with wrong types ------------------------------------------------------


@pytest.fixture(scope="module")
def members() -> dict[str, bytes]:
    with zipfile.ZipFile(require_real(ENSENSO_ZIP)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def _with(members: dict[str, bytes], key: str, value) -> dict[str, bytes]:
    node = json.loads(members[f"{BASE}_calib.json"])
    parent = node
    *path, last = key.split("/")
    for part in path:
        parent = parent[part]
    parent[last] = value(parent[last]) if callable(value) else value
    return dict(members) | {f"{BASE}_calib.json": json.dumps(node).encode()}


@pytest.mark.real_data
@pytest.mark.parametrize(
    ("key", "value", "problem"),
    [
        ("Calibration/Monocular/Left/Camera", lambda m: [[str(v) for v in col] for col in m], "numbers only"),
        ("Calibration/Monocular/Left/Camera", lambda m: [m[0], m[1][:2], m[2]], "ragged"),
        ("Calibration/Monocular/Left/Camera", [[0, 0, 0], [0, 0, 0], [0, 0, 0]], "positive focal lengths"),
        ("Calibration/Stereo/Left/Camera", lambda m: [[-abs(m[0][0]), 0, 0], m[1], m[2]], "positive focal lengths"),
        ("Calibration/Stereo/Right/Camera", lambda m: [m[0], m[1], [0, 0, 0]], "singular"),
        ("Calibration/Stereo/Reprojection", lambda m: [[True] * 4] * 4, "numbers only"),
        ("Calibration/Monocular/Right/Distortion", lambda d: ["0.1"] * 5 if isinstance(d, list) else d, "numbers"),
    ],
)
def test_camera_json_values_of_the_wrong_type_or_a_singular_camera_are_refused(
    members, tmp_path, capsys, key, value, problem
):
    path = tmp_path / "bad.zip"
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in _with(members, key, value).items():
            archive.writestr(name, data)
    line = inspect_line(capsys, path)
    assert "bad.zip" in line and problem in line and key in line


@pytest.mark.real_data
def test_a_link_with_strings_is_refused_only_when_it_is_applied(members, tmp_path, capsys):
    path = tmp_path / "link.zip"
    files = _with(members, "Link", {"Rotation": {"Angle": 0.5, "Axis": ["1", "0", "0"]}, "Translation": [1, 2, 3]})
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    assert read_scene(path).width == 1280  # the Link is not read without --apply-link
    capsys.readouterr()
    assert binpick(["inspect", str(path), "--apply-link"]) == 2
    assert "Link/Rotation/Axis must hold numbers only" in capsys.readouterr().err


# --- names printed safely ---------------------------------------------------------------------


def test_file_names_with_newlines_and_escape_sequences_are_printed_escaped(tmp_path, capsys):
    path = write_depth_tiff(tmp_path / "new\nline\x1b[31m.tif")
    line = inspect_line(capsys, path)
    assert "new\\nline\\x1b[31m.tif" in line and "\x1b" not in line


def test_printable_keeps_unicode_and_escapes_only_control_characters():
    assert printable("bin ünï 漢字.tif") == "bin ünï 漢字.tif"
    assert printable("a\tb\rc\x00d\x7f") == "a\\tb\\rc\\x00d\\x7f"


def test_what_libpng_says_about_a_corrupt_png_is_folded_into_the_one_line(tmp_path, capfd):
    import struct
    import zlib

    import cv2
    import numpy as np

    _, encoded = cv2.imencode(".png", (np.arange(64 * 48, dtype=np.uint16).reshape(48, 64) * 10))
    raw = bytearray(encoded.tobytes())
    at = raw.find(b"IDAT")
    (length,) = struct.unpack(">I", raw[at - 4 : at])
    raw[at + 14 : at + 34] = b"\xff" * 20  # corrupt the compressed data, then make the chunk's CRC right again
    raw[at + 4 + length : at + 8 + length] = struct.pack(">I", zlib.crc32(raw[at : at + 4 + length]))
    path = tmp_path / "corrupt.png"
    path.write_bytes(bytes(raw))
    (tmp_path / "corrupt.json").write_text(json.dumps({"fx": 50, "fy": 50, "cx": 32, "cy": 24, "depth_scale_m": 0.001}))
    capfd.readouterr()
    assert binpick(["inspect", str(path)]) == 2
    err = capfd.readouterr().err  # file descriptor 2 itself: what libpng writes there too
    assert err.count("\n") == 1 and "corrupt.png: PNG is truncated or corrupt (libpng error:" in err


def test_a_pcd_header_promising_a_grid_of_billions_with_ten_points_is_refused(tmp_path, capsys):
    header = (
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2147483648\nHEIGHT 2147483648\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 10\nDATA ascii\n"
    )
    path = tmp_path / "lying.pcd"
    path.write_text(header + "0.1 0.2 0.5\n" * 10)
    capsys.readouterr()
    assert binpick(["inspect", str(path), "--fx", "500", "--fy", "500", "--cx", "320", "--cy", "240"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lying.pcd: PCD header's WIDTH x HEIGHT" in err


@pytest.mark.parametrize(
    ("intrinsics", "problem"),
    [
        ({"fx": -500.0, "fy": 500.0, "cx": 4.0, "cy": 3.0}, "fx must be a positive"),
        ({"fx": 500.0, "fy": 500.0, "cx": 4.0, "cy": 3.0, "width": 640, "height": 480}, "says the image is 640x480"),
        ({"K": [["500", 0, 4], [0, 500, 3], [0, 0, 1]]}, "K must hold numbers only"),
        ({"K": [[500, 0, 4], [0, 500], [0, 0, 1]]}, "K is a ragged array"),
        ({"Calibration": {"Stereo": {"Left": {"Camera": [[500, 0, 0], [0, 500, 0], [4, 3, 1]]}}}, "Sensor": {"Size": "12"}},
         "Sensor/Size must be [width, height]"),
    ],
)  # fmt: skip
def test_sidecar_values_no_camera_can_have_are_refused_naming_the_sidecar(tmp_path, capsys, intrinsics, problem):
    scene = depth_tiff_with_sidecar(tmp_path, json.dumps({**intrinsics, "depth_scale_m": 1.0}).encode())
    line = inspect_line(capsys, scene)
    assert "scene.json" in line and problem in line


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_a_ply_whose_vertices_follow_another_element_and_lie_about_their_count_is_refused(tmp_path, capsys, binary):
    import numpy as np

    fmt = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {fmt} 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
        "element vertex 500\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    vertices = np.array([[0, 0, 0.5], [0.1, 0, 0.5]], np.float32)
    if binary:
        body = bytes([3]) + np.array([0, 1, 0], "<i4").tobytes() + vertices.astype("<f4").tobytes()
    else:
        body = ("3 0 1 0\n" + "".join(f"{x} {y} {z}\n" for x, y, z in vertices)).encode()
    path = tmp_path / "lying.ply"
    path.write_bytes(header.encode() + body)
    capsys.readouterr()
    flags = ["--fx", "500", "--fy", "500", "--cx", "320", "--cy", "240", "--width", "640", "--height", "480"]
    assert binpick(["inspect", str(path), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lying.ply: header promises" in err


def test_an_encrypted_archive_member_is_one_line(tmp_path, capsys):
    path = tmp_path / "locked.zip"
    with zipfile.ZipFile(path, "w") as archive:
        for side in ("calib.json", "left.png", "right.png"):
            archive.writestr(f"{BASE}_{side}", b"{}")
    raw = bytearray(path.read_bytes())
    for signature, flag_at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):  # local and central headers
        at = raw.find(signature)
        while at >= 0:
            raw[at + flag_at] |= 0x01  # "encrypted"
            at = raw.find(signature, at + 4)
    path.write_bytes(bytes(raw))
    line = inspect_line(capsys, path)
    assert "locked.zip: member" in line and "encrypted" in line


def test_every_json_file_nested_too_deeply_is_one_error_not_a_recursion_error(tmp_path):
    from store.errors import ConfigError
    from store.jsonio import read_json

    path = tmp_path / "deep.gt.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ConfigError, match=r"deep\.gt\.json: cannot read ground truth \(JSON nested too deeply\)"):
        read_json(path, "ground truth", ConfigError)
