"""``binpick inspect``: reports, previews, and one clear line for every kind of bad input."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from cli.main import main
from store.write import write_point_map_tiff
from tests.conftest import CORNELL_TIFF, ENSENSO_ZIP, require_real
from tests.store.scene_strategies import fixed_scene

CORNELL_FLAGS = ["--fx", "585.6", "--fy", "585.6", "--cx", "320", "--cy", "240"]


def run(capsys, *argv: str) -> tuple[int, list[str], list[str]]:
    code = main(["inspect", *argv])
    out, err = capsys.readouterr()
    return code, out.splitlines(), err.splitlines()


@pytest.fixture(scope="module")
def ensenso_zip() -> Path:
    return require_real(ENSENSO_ZIP)


@pytest.mark.real_data
def test_inspect_real_ensenso_zip_json(capsys, ensenso_zip, tmp_path):
    code, out, err = run(capsys, str(ensenso_zip), "--json", "--preview", str(tmp_path / "ens.png"))
    assert code == 0 and err == [] and len(out) == 1
    r = json.loads(out[0])
    assert (r["width"], r["height"], r["format"]) == (1280, 1024, "ensenso-filecamera")
    assert r["camera"]["model"] == "pinhole" and {"fx", "fy", "cx", "cy"} <= set(r["camera"])
    assert r["valid_fraction"] >= 0.15 and 0.45 <= r["z_median_m"] <= 0.65
    assert r["z_min_m"] <= r["z_median_m"] <= r["z_max_m"] and r["path"] == str(ensenso_zip)
    preview = cv2.imread(str(tmp_path / "ens.png"))
    assert preview.shape == (1024, 1280, 3) and preview[500, 600].any()


@pytest.mark.real_data
def test_inspect_cornell_tiff_with_intrinsics_on_the_command_line(capsys):
    code, out, _ = run(capsys, str(require_real(CORNELL_TIFF)), "--json", *CORNELL_FLAGS)
    r = json.loads(out[0])
    assert code == 0 and r["format"] == "depth-tiff" and r["camera"]["fx"] == 585.6 and r["camera"]["cx"] == 320
    assert 0.5 < r["z_median_m"] < 2.0


def test_inspect_folder_reports_every_scene_and_numbers_previews(capsys, tmp_path):
    for i in range(2):
        write_point_map_tiff(tmp_path / "scenes" / f"s{i}.tiff", fixed_scene(seed=i))
    code, out, err = run(capsys, str(tmp_path / "scenes"), "--preview", str(tmp_path / "out.png"))
    assert code == 0 and err == [] and len(out) == 2
    assert "pointmap-tiff 8x6" in out[0] and "pinhole fx=500.00" in out[0]
    assert sorted(p.name for p in tmp_path.glob("out*.png")) == ["out-0.png", "out-1.png"]
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "out-0.png").stat().st_mode & 0o777 == 0o666 & ~umask


def test_inspect_telecentric_text_line(capsys, tmp_path):
    from store.write import write_telecentric_tiff

    write_telecentric_tiff(tmp_path / "r.tif", fixed_scene("telecentric"))
    code, out, _ = run(capsys, str(tmp_path / "r.tif"), "--json")
    assert code == 0 and json.loads(out[0])["camera"] == {
        "model": "telecentric", "width": 8, "height": 6, "pixel_size_m": 0.001, "cx": 4.0, "cy": 3.0,
    }  # fmt: skip


def _pcd(path: Path, claimed: int, held: int) -> Path:
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {claimed}\nHEIGHT 1\nPOINTS {claimed}\nDATA binary\n"
    )
    path.write_bytes(header.encode() + np.full((held, 3), 0.5, dtype="<f4").tobytes())
    return path


def _ply(path: Path, claimed: int, held: int) -> Path:
    header = f"ply\nformat ascii 1.0\nelement vertex {claimed}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    path.write_text(header + "0 0 0.5\n" * held)
    return path


def _zip_with_calib(path: Path, calib: dict) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        with zipfile.ZipFile(require_real(ENSENSO_ZIP)) as real:
            for name in real.namelist():
                data = json.dumps(calib).encode() if name.endswith("_calib.json") else real.read(name)
                archive.writestr(name, data)
    return path


def _bad_missing(tmp: Path) -> Path:
    return tmp / "absent.tiff"


def _bad_extension(tmp: Path) -> Path:
    (tmp / "scene.obj").write_text("v 0 0 0\n")
    return tmp / "scene.obj"


def _bad_truncated_zip(tmp: Path) -> Path:
    data = require_real(ENSENSO_ZIP).read_bytes()
    (tmp / "cut.zip").write_bytes(data[: len(data) // 2])
    return tmp / "cut.zip"


def _bad_calib_keys(tmp: Path) -> Path:
    return _zip_with_calib(tmp / "nokeys.zip", {"Sensor": {"Size": [1280, 1024]}})


def _bad_png_depth(tmp: Path) -> Path:
    cv2.imwrite(str(tmp / "rgb.png"), np.zeros((4, 5, 3), dtype=np.uint8))
    return tmp / "rgb.png"


def _bad_all_nan(tmp: Path) -> Path:
    tifffile.imwrite(tmp / "nan.tiff", np.full((4, 5, 3), np.nan, dtype=np.float32), photometric="rgb")
    return tmp / "nan.tiff"


def _bad_empty_file(tmp: Path) -> Path:
    (tmp / "empty.pcd").write_bytes(b"")
    return tmp / "empty.pcd"


def _bad_empty_folder(tmp: Path) -> Path:
    (tmp / "nothing" / "inside").mkdir(parents=True)
    (tmp / "nothing" / "notes.txt").write_text("no scenes here")
    return tmp / "nothing"


def _bad_zip_without_capture(tmp: Path) -> Path:
    with zipfile.ZipFile(tmp / "other.enscam", "w") as archive:
        archive.writestr("readme.txt", "hello")
    return tmp / "other.enscam"


def _bad_tiff_shape(tmp: Path) -> Path:
    tifffile.imwrite(tmp / "two.tiff", np.ones((4, 5, 2), dtype=np.float32), planarconfig="contig")
    return tmp / "two.tiff"


def _depth_png(tmp: Path) -> tuple[Path, bytes]:
    from store.write import write_depth_png

    write_depth_png(tmp / "d.png", fixed_scene(h=30, w=40), 0.001)
    (tmp / "d.json").unlink()  # the camera comes from the flags; nothing but the PNG itself
    return tmp / "d.png", (tmp / "d.png").read_bytes()


def _bad_png_crc(tmp: Path) -> Path:
    path, raw = _depth_png(tmp)
    at = raw.index(b"IDAT") + 20
    path.write_bytes(raw[:at] + bytes([raw[at] ^ 0x55]) + raw[at + 1 :])
    return path


def _bad_png_cut(tmp: Path) -> Path:
    path, raw = _depth_png(tmp)
    path.write_bytes(raw[: raw.index(b"IDAT") + 30])
    return path


def _bad_ascii_ply(tmp: Path) -> Path:
    header = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    (tmp / "bad.ply").write_text(header + "0 0 0.5\n0 0x 0.5\n0 0 0.5\n")
    return tmp / "bad.ply"


def _bad_tiff_ifd(tmp: Path) -> Path:
    write_point_map_tiff(tmp / "ifd.tiff", fixed_scene())
    raw = bytearray((tmp / "ifd.tiff").read_bytes())
    raw[4:8] = (len(raw) + 1000).to_bytes(4, "little")  # first IFD beyond the end: tifffile logs a warning
    (tmp / "ifd.tiff").write_bytes(bytes(raw))
    return tmp / "ifd.tiff"


def _bad_ascii_pcd(tmp: Path) -> Path:
    header = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n"
    (tmp / "bad.pcd").write_text(header + "0 0 0.5\n0 0 abc\n0 0 0.5\n")
    return tmp / "bad.pcd"


def _bad_pcd_field_size(tmp: Path) -> Path:
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 3 3 3\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 4\nHEIGHT 1\nPOINTS 4\nDATA binary\n"
    )
    (tmp / "size3.pcd").write_bytes(header.encode() + bytes(36))
    return tmp / "size3.pcd"


BAD = {
    "missing file": (_bad_missing, "no such file"),
    "unknown extension": (_bad_extension, "unknown scene extension"),
    "truncated zip": (_bad_truncated_zip, "not a readable zip archive"),
    "calibration keys missing": (_bad_calib_keys, "missing the key Calibration/Monocular/Left/Camera"),
    "wrong png bit depth": (_bad_png_depth, "expected a 16-bit single-channel depth PNG, got 8-bit RGB"),
    "all-NaN point map": (_bad_all_nan, "no valid pixel"),
    "pcd promising more points": (
        lambda t: _pcd(t / "short.pcd", 100, 60),
        "header promises 100 points, the file holds 60",
    ),
    "ply promising more points": (
        lambda t: _ply(t / "short.ply", 100, 60),
        "header promises 100 points, the file holds 60",
    ),
    "pcd claiming a billion points": (lambda t: _pcd(t / "huge.pcd", 10**9, 10), "header claims 1,000,000,000 points"),
    "ply claiming a billion points": (lambda t: _ply(t / "huge.ply", 10**9, 10), "header claims 1,000,000,000 points"),
    "empty file": (_bad_empty_file, "PCD header has no DATA line"),
    "folder without scenes": (_bad_empty_folder, "folder holds no scene files"),
    "archive without a capture": (_bad_zip_without_capture, "no Ensenso capture inside"),
    "tiff of two channels": (_bad_tiff_shape, "expected 1 channel (depth) or 3 channels (XYZ)"),
    "png with a corrupt chunk": (_bad_png_crc, "PNG is corrupt (CRC mismatch in chunk 'IDAT'"),
    "truncated png": (_bad_png_cut, "PNG is truncated"),
    "tiff whose first page is past the end": (_bad_tiff_ifd, "not a readable TIFF"),
    "ascii pcd with a malformed number": (
        _bad_ascii_pcd,
        "PCD point data is malformed (could not convert string 'abc'",
    ),
    "pcd with a field size open3d refuses": (
        _bad_pcd_field_size,
        "open3d cannot read it (Unsupported size 3 for data type F.)",
    ),
    "ascii ply with a malformed number": (_bad_ascii_ply, "PLY vertex data is malformed"),
}


@pytest.mark.real_data
@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_gives_one_line_naming_the_file_exit_2_and_writes_nothing(capfd, tmp_path, case):
    make, message = BAD[case]
    bad = make(tmp_path)
    before = sorted(tmp_path.rglob("*"))
    # capfd: also what native libraries (libpng, open3d, tifffile's logger) would print on stderr
    code, out, err = run(capfd, str(bad), "--json", "--preview", str(tmp_path / "preview.png"), *CORNELL_FLAGS)
    assert code == 2 and out == []
    assert len(err) == 1, err
    assert str(bad) in err[0] and message in err[0] and "Traceback" not in err[0]
    assert sorted(tmp_path.rglob("*")) == before


def test_one_bad_file_among_good_ones_still_writes_no_preview(capsys, tmp_path):
    write_point_map_tiff(tmp_path / "good.tiff", fixed_scene())
    bad = _bad_all_nan(tmp_path)
    code, out, err = run(capsys, str(tmp_path / "good.tiff"), str(bad), "--preview", str(tmp_path / "p.png"))
    assert code == 2 and len(out) == 1 and len(err) == 1 and "nan.tiff" in err[0]
    assert not list(tmp_path.glob("p*.png"))


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--fx", "500"], "--fy, --cx, --cy missing"),
        (["--pixel-size-m", "0.001", "--fx", "5"], "cannot be combined"),
        (["--width", "10", "--height", "10"], "need a camera"),
        (["--depth-scale-m", "-1"], "--depth-scale-m"),
        (["--fx", "500", "--fy", "500", "--cx", "inf", "--cy", "10"], "--cx: must be a finite number"),
        (["--pixel-size-m", "nan"], "--pixel-size-m: must be a finite number"),
    ],
)
def test_bad_flag_combinations_are_one_line(capsys, tmp_path, flags, message):
    code, _, err = run(capsys, str(tmp_path), *flags)
    assert code == 2 and len(err) == 1 and message in err[0]


def test_help_mentions_the_preview_index_suffix(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["inspect", "--help"])
    assert exit_.value.code == 0
    assert "OUT-0.png" in capsys.readouterr().out


def test_no_path_is_a_one_line_error(capsys):
    code, out, err = run(capsys)
    assert code == 2 and out == [] and len(err) == 1 and "at least one PATH" in err[0]


def test_a_stray_far_off_point_in_a_telecentric_view_is_one_line_not_a_huge_image(capfd, tmp_path):
    points = np.array([[0, 0, 0.5], [1e30, 1e30, 0.5], [0.01, 0.01, 0.5]], dtype="<f4")
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n"
    )
    (tmp_path / "far.pcd").write_bytes(header.encode() + points.tobytes())
    code, out, err = run(capfd, str(tmp_path / "far.pcd"), "--pixel-size-m", "0.001")
    assert code == 2 and out == [] and len(err) == 1
    assert "far.pcd: the cloud spans 1e+30 x 1e+30 m" in err[0] and "pixels binpick allocates" in err[0]


def test_points_projecting_to_huge_pixels_are_dropped_silently(capfd, tmp_path):
    points = np.array([[0, 0, 0.5], [1e3, 1e3, 1e-30], [0.01, 0.01, 0.5]], dtype="<f4")
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n"
    )
    (tmp_path / "near.pcd").write_bytes(header.encode() + points.tobytes())
    code, out, err = run(
        capfd, str(tmp_path / "near.pcd"), "--json", "--fx", "500", "--fy", "500", "--cx", "10", "--cy", "10"
    )
    assert code == 0 and err == []
    r = json.loads(out[0])
    assert (r["width"], r["height"], r["z_max_m"]) == (21, 21, 0.5) and r["valid_fraction"] == round(2 / 441, 6)


def test_an_unwritable_preview_place_is_one_line(capfd, tmp_path):
    write_point_map_tiff(tmp_path / "good.tiff", fixed_scene())
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "p.png").mkdir()  # a folder where the preview should go
    for preview in ("/proc/p.png", str(tmp_path / "taken" / "p.png")):
        code, _, err = run(capfd, str(tmp_path / "good.tiff"), "--preview", preview)
        assert code == 2 and len(err) == 1 and "--preview: cannot write" in err[0], err
    assert list((tmp_path / "taken" / "p.png").iterdir()) == []
