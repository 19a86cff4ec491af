"""MERL .binary I/O: layout, scale factors, bit-exact round trips, typed errors on bad files."""

import json
import os

import numpy as np
import pytest

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io import merl

N = 1458000
SIZE = 34_992_012


def _write_raw(path, raw, dims=(90, 90, 180), extra=b""):
    """An independent MERL writer: header + raw float64 blocks, no scaling."""
    with open(path, "wb") as f:
        f.write(np.asarray(dims, dtype="<i4").tobytes())
        f.write(np.asarray(raw, dtype="<f8").tobytes())
        f.write(extra)


@pytest.fixture(scope="module")
def raw():
    rng = np.random.default_rng(7)
    r = rng.uniform(0.0, 2000.0, size=(3, N))
    r[:, :1000] = -1.0  # "no data"
    return r


def test_constants_match_reference(refdata):
    ref = json.loads((refdata / "merl_index_vectors.json").read_text())
    assert list(merl.MERL_DIMS) == ref["dims_header"]
    np.testing.assert_allclose(merl.MERL_SCALES, ref["scales"], rtol=1e-15)
    assert merl.MERL_FILE_SIZE == 12 + 3 * N * 8 == SIZE


def test_read_applies_scales_to_an_independently_written_file(tmp_path, raw):
    p = tmp_path / "ref.binary"
    _write_raw(p, raw)
    rgb = merl.read_merl(p)
    assert rgb.shape == (N, 3) and rgb.dtype == np.float64
    for c, s in enumerate((1 / 1500, 1.15 / 1500, 1.66 / 1500)):
        np.testing.assert_array_equal(rgb[:, c], raw[c] * s)
    assert (rgb[:1000] < 0).all()  # no-data stays negative


def test_file_values_round_trip_bit_exact(tmp_path, raw):
    src = tmp_path / "src.binary"
    _write_raw(src, raw)
    rgb = merl.read_merl(src)
    out = tmp_path / "out.binary"
    merl.write_merl(out, rgb)
    assert os.path.getsize(out) == SIZE
    back = merl.read_merl(out)
    np.testing.assert_array_equal(back, rgb)  # every value of a MERL file reads back bit-exactly
    # the header is the independent writer's
    assert out.read_bytes()[:12] == src.read_bytes()[:12]
    # the raw blocks agree with the source within one ulp (the multiplication by the scale is not injective)
    got = np.fromfile(out, dtype="<f8", offset=12).reshape(3, N)
    np.testing.assert_array_max_ulp(got, raw, maxulp=1)
    # nothing but the file is left in the directory (atomic write through a temporary sibling)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.binary", "src.binary"]


def test_arbitrary_values_within_one_ulp(tmp_path):
    rng = np.random.default_rng(3)
    rgb = rng.uniform(0.0, 5.0, size=(N, 3))
    p = tmp_path / "a.binary"
    merl.write_merl(p, rgb)
    back = merl.read_merl(p)
    np.testing.assert_array_max_ulp(back, rgb, maxulp=1)
    assert np.mean(back == rgb) > 0.85  # most are exact


@pytest.mark.parametrize(
    "case, match",
    [
        ("truncated", "truncated"),
        ("header_only", "truncated"),
        ("tiny", "truncated"),
        ("oversized", "oversized"),
        ("wrong_dims", "expected \\(90, 90, 180\\)"),
        ("wrong_product", "product"),
        ("nan", "NaN/Inf"),
        ("inf", "NaN/Inf"),
    ],
)
def test_bad_files_raise_file_format_error_naming_the_file(tmp_path, raw, case, match):
    p = tmp_path / f"{case}.binary"
    if case == "truncated":
        _write_raw(p, raw)
        with open(p, "r+b") as f:
            f.truncate(SIZE - 100)
    elif case == "header_only":
        _write_raw(p, raw[:, :0])
    elif case == "tiny":
        p.write_bytes(b"\x5a\x00\x00")
    elif case == "oversized":
        _write_raw(p, raw, extra=b"\0" * 8)
    elif case == "wrong_dims":
        _write_raw(p, raw, dims=(180, 90, 90))
    elif case == "wrong_product":
        _write_raw(p, raw, dims=(90, 90, 90))
    else:
        bad = raw.copy()
        bad[1, 12345] = np.nan if case == "nan" else np.inf
        _write_raw(p, bad)
    with pytest.raises(FileFormatError, match=match) as info:
        merl.read_merl(p)
    assert str(p) in str(info.value) and info.value.path == str(p)


def test_missing_file(tmp_path):
    p = tmp_path / "nope.binary"
    with pytest.raises(MissingFileError, match="nope.binary"):
        merl.read_merl(p)
    with pytest.raises(FileFormatError, match="directory"):
        merl.read_merl(tmp_path)


def test_write_rejects_bad_tables(tmp_path):
    with pytest.raises(InputError, match="shape"):
        merl.write_merl(tmp_path / "x.binary", np.zeros((N, 1)))
    bad = np.zeros((N, 3))
    bad[5, 2] = np.nan
    with pytest.raises(InputError, match="NaN"):
        merl.write_merl(tmp_path / "x.binary", bad)
    assert not any(tmp_path.iterdir())  # nothing written
