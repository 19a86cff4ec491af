"""OpenEXR channels (faceskin.io.exr) and sRGB PNG previews (faceskin.io.png)."""

from __future__ import annotations

import os

import imageio.v3 as iio
import numpy as np
import OpenEXR
import pytest
from skimage.color import xyz2rgb
from skimage.color.colorconv import xyz_from_rgb

from faceskin.errors import FaceskinError, FileFormatError, InputError, MissingFileError
from faceskin.io.exr import (
    natural_sorted,
    read_channels,
    read_exr,
    read_exr_info,
    read_rgb,
    write_channels,
    write_exr,
    write_rgb,
)
from faceskin.io.png import srgb_decode, srgb_encode, write_png


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


def _special_values(rng, shape) -> np.ndarray:
    """float32 data with the awkward values a lossless format must keep bit for bit."""
    a = rng.normal(scale=1e3, size=shape).astype(np.float32)
    flat = a.reshape(-1)
    specials = np.array(
        [np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-45, -1e-45, np.finfo(np.float32).max, np.finfo(np.float32).tiny],
        dtype=np.float32,
    )
    flat[: specials.size] = specials
    return a


@pytest.mark.parametrize("compression", ["zip", "none", "piz"])
def test_float_round_trip_is_bit_exact_with_arbitrary_names(tmp_path, compression):
    rng = np.random.default_rng(1)
    names = ["R", "G", "B", "c0", "c1", "c2", "c10", "diffuse.R", "mask"]
    channels = {n: _special_values(rng, (13, 17)) for n in names}
    p = tmp_path / "a.exr"
    write_exr(p, channels, compression=compression)
    back = read_exr(p)
    assert list(back) == natural_sorted(names)  # c2 before c10
    assert list(back)[3:7] == ["c0", "c1", "c2", "c10"]
    for n in names:
        assert back[n].dtype == np.float32 and back[n].shape == (13, 17) and back[n].flags.c_contiguous
        np.testing.assert_array_equal(_bits(back[n]), _bits(channels[n]))  # NaN payloads, -0, subnormals


def test_non_float32_and_non_contiguous_input(tmp_path):
    # The OpenEXR binding mis-writes strided arrays; write_exr must hand it contiguous copies.
    rng = np.random.default_rng(2)
    big = rng.random((20, 30))  # float64
    view = big[::2, ::3]
    p = tmp_path / "v.exr"
    write_exr(p, {"Y": view, "I": np.arange(100).reshape(10, 10)})
    back = read_exr(p)
    np.testing.assert_array_equal(back["Y"], view.astype(np.float32))
    np.testing.assert_array_equal(back["I"], np.arange(100, dtype=np.float32).reshape(10, 10))


def test_half_round_trip_and_overflow(tmp_path):
    rng = np.random.default_rng(3)
    img = (rng.random((8, 9, 3)) * 100).astype(np.float32)
    p = tmp_path / "h.exr"
    write_rgb(p, img, half=True)
    back = read_rgb(p)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, img.astype(np.float16).astype(np.float32))
    assert np.abs(back - img).max() <= 100 * 2.0**-11  # half precision: 11 significant bits
    with pytest.raises(InputError, match="half-float range"):
        write_exr(tmp_path / "o.exr", {"R": np.full((2, 2), 7e4)}, half=True)
    assert not (tmp_path / "o.exr").exists()


def test_rgb_and_channel_stacks(tmp_path):
    rng = np.random.default_rng(4)
    img = rng.random((12, 16, 3)).astype(np.float32)
    write_rgb(tmp_path / "rgb.exr", img)
    np.testing.assert_array_equal(read_rgb(tmp_path / "rgb.exr"), img)
    coeffs = rng.random((6, 6, 12)).astype(np.float32)
    names = [f"c{k}" for k in range(12)]
    write_channels(tmp_path / "c.exr", coeffs, names)
    np.testing.assert_array_equal(read_channels(tmp_path / "c.exr", names), coeffs)
    # any order, any subset
    np.testing.assert_array_equal(read_channels(tmp_path / "c.exr", ["c11", "c0"]), coeffs[:, :, [11, 0]])
    assert read_exr_info(tmp_path / "c.exr") == (6, 6, names)
    with pytest.raises(FileFormatError, match=r"c\.exr: has no channel\(s\) \['c12'\]"):
        read_channels(tmp_path / "c.exr", ["c0", "c12"])
    with pytest.raises(FileFormatError, match="no channel"):
        read_rgb(tmp_path / "c.exr")


def test_foreign_file_without_checksum_is_read(tmp_path):
    """A file written by another tool (no faceskin_crc32 attribute) reads as stored."""
    rng = np.random.default_rng(5)
    r = rng.random((5, 7)).astype(np.float32)
    g = rng.random((5, 7)).astype(np.float16)
    p = tmp_path / "foreign.exr"
    with OpenEXR.File({"compression": OpenEXR.PIZ_COMPRESSION, "type": OpenEXR.scanlineimage}, {"R": r, "G": g}) as f:
        f.write(str(p))
    back = read_exr(p)
    np.testing.assert_array_equal(back["R"], r)
    np.testing.assert_array_equal(back["G"], g.astype(np.float32))


def test_missing_garbage_truncated_and_damaged_files(tmp_path):
    with pytest.raises(MissingFileError, match="nope.exr: no such file"):
        read_exr(tmp_path / "nope.exr")
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"this is not an EXR file" * 10)
    with pytest.raises(FileFormatError, match="junk.exr: not a readable OpenEXR"):
        read_exr(junk)
    with pytest.raises(FileFormatError, match="not a regular file"):
        read_exr(tmp_path)

    rng = np.random.default_rng(6)
    img = rng.random((40, 50, 3)).astype(np.float32)
    good = tmp_path / "good.exr"
    write_rgb(good, img, compression="none")
    data = good.read_bytes()
    for frac in (0.05, 0.3, 0.6, 0.99):
        cut = tmp_path / f"cut{frac}.exr"
        cut.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(FileFormatError, match=f"cut{frac}.exr"):
            read_exr(cut)
    # One flipped bit inside uncompressed pixel data decodes without complaint from
    # OpenEXR; the CRC attribute catches it.
    damaged = bytearray(data)
    damaged[-9] ^= 0x10
    bad = tmp_path / "damaged.exr"
    bad.write_bytes(bytes(damaged))
    with pytest.raises(FileFormatError, match="damaged.exr: channel '.' fails its CRC-32 check"):
        read_exr(bad)


def test_uint_channels_are_refused(tmp_path):
    p = tmp_path / "u.exr"
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"ID": np.arange(6, dtype=np.uint32).reshape(2, 3)}) as f:
        f.write(str(p))
    with pytest.raises(FileFormatError, match="'ID' is uint32"):
        read_exr(p)


def test_bad_arguments(tmp_path):
    p = tmp_path / "x.exr"
    with pytest.raises(InputError, match="different shapes"):
        write_exr(p, {"R": np.zeros((2, 3)), "G": np.zeros((3, 2))})
    with pytest.raises(InputError, match=r"\(H, W\)"):
        write_exr(p, {"R": np.zeros((2, 3, 1))})
    with pytest.raises(InputError, match="non-empty"):
        write_exr(p, {})
    with pytest.raises(InputError, match="compression"):
        write_exr(p, {"R": np.zeros((2, 2))}, compression="dwaa")  # lossy: refused
    with pytest.raises(InputError, match=r"\(H, W, 3\)"):
        write_rgb(p, np.zeros((4, 4)))
    assert not p.exists()
    assert issubclass(InputError, FaceskinError)


def test_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    p = tmp_path / "keep.exr"
    old = np.full((3, 3), 7.0, dtype=np.float32)
    write_exr(p, {"Y": old})

    class Boom(RuntimeError):
        pass

    class FakeFile:
        def __init__(self, *a):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def write(self, filename):
            with open(filename, "wb") as fh:
                fh.write(b"half a file")
            raise Boom("disk full")

    import faceskin.io.exr as exr_mod

    monkeypatch.setattr(exr_mod.OpenEXR, "File", FakeFile, raising=True)
    with pytest.raises(Boom):
        write_exr(p, {"Y": np.zeros((3, 3))})
    monkeypatch.undo()
    np.testing.assert_array_equal(read_exr(p)["Y"], old)
    assert sorted(os.listdir(tmp_path)) == ["keep.exr"]  # no temporary left behind


# --- PNG previews ------------------------------------------------------------------


def test_srgb_oetf_matches_scikit_image():
    """Our OETF against skimage's xyz2rgb (an independent implementation of IEC 61966-2-1)."""
    linear = np.linspace(0.0, 1.0, 1001)
    rgb = np.stack([linear, linear[::-1], np.sqrt(linear)], axis=-1)
    xyz = rgb @ xyz_from_rgb.T
    np.testing.assert_allclose(srgb_encode(rgb), xyz2rgb(xyz), atol=1e-12)
    np.testing.assert_allclose(srgb_decode(srgb_encode(rgb)), rgb, atol=1e-12)


def test_write_png_values(tmp_path):
    # linear -> 8-bit code, computed by hand from the standard's two pieces
    linear = np.array([0.0, 0.001, 0.0031308, 0.18, 0.5, 1.0, 3.0, -2.0, np.inf])
    expected = np.array([0, 3, 10, 118, 188, 255, 255, 0, 255], dtype=np.uint8)
    # 0.001 * 12.92 * 255 = 3.29; 0.18 -> 0.4614 -> 117.66; 0.5 -> 0.7354 -> 187.52
    img = np.broadcast_to(linear[None, :, None], (2, linear.size, 3)).copy()
    p = tmp_path / "v.png"
    write_png(p, img)
    code = iio.imread(p)
    assert code.dtype == np.uint8 and code.shape == (2, linear.size, 3)
    np.testing.assert_array_equal(code[0, :, 0], expected)
    # exposure is a plain multiplier before the curve
    write_png(tmp_path / "e.png", img[:, :7] / 4.0, exposure=4.0)
    np.testing.assert_array_equal(iio.imread(tmp_path / "e.png"), code[:, :7])
    # grey input
    write_png(tmp_path / "g.png", np.full((3, 4), 0.5))
    assert np.all(iio.imread(tmp_path / "g.png") == 188)


def test_write_png_errors(tmp_path):
    with pytest.raises(InputError, match="NaN"):
        write_png(tmp_path / "n.png", np.full((2, 2, 3), np.nan))
    with pytest.raises(InputError, match="exposure"):
        write_png(tmp_path / "n.png", np.zeros((2, 2, 3)), exposure=0.0)
    with pytest.raises(InputError, match="shape"):
        write_png(tmp_path / "n.png", np.zeros((2, 2, 4)))
    assert not (tmp_path / "n.png").exists()
