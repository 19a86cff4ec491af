"""The per-tile fits on Dask worker processes equal the single-process fit, bit for bit.

One small virtual capture (64^2 maps and images, 16 lights, 4 cameras; ~5 s
to make), its lumitexel store cut into 256-surfel tiles (so that several
tiles are in flight and their results come back out of order); a
LocalCluster of 2 worker processes with 1 thread each, shared by the tests.
"""

import functools

import numpy as np
import pytest

from faceskin._parallel import resolve_workers
from faceskin.cli.main import EXIT_USER_ERROR, main
from faceskin.errors import InputError
from faceskin.fit import lumitexels as lumitexels_mod
from faceskin.fit.distributed import IN_FLIGHT_PER_SLOT, TilePool, map_tiles
from faceskin.fit.pipeline import FitOptions, fit_capture
from faceskin.io.capture_bundle import read_capture

SIZE, TILE_SIZE = 64, 256  # SIZE: conftest.py's tiny capture (TINY_SIZE)


@pytest.fixture(scope="module")
def basis(small_basis):
    return small_basis


@pytest.fixture(scope="module")
def capture(tiny_capture_path):
    return read_capture(tiny_capture_path)


@pytest.fixture(scope="module")
def pool():
    with TilePool("processes", n_workers=2, threads_per_worker=1) as p:
        yield p


@pytest.fixture(scope="module")
def small_tiles():
    """fit_capture's lumitexel store in TILE_SIZE tiles (the default, 16,384, would make one tile here)."""
    mp = pytest.MonkeyPatch()
    mp.setattr(lumitexels_mod, "extract_lumitexels",
               functools.partial(lumitexels_mod.extract_lumitexels, tile_size=TILE_SIZE))
    yield
    mp.undo()


def _fit(capture, basis, scheduler):
    opts = FitOptions(size=SIZE, n_nmf=2, nmf_ks=(1, 2), disk_filter=False, refine_albedo=True)
    return fit_capture(capture, basis, opts, progress=False, scheduler=scheduler)


def test_dask_and_single_process_results_equal(capture, basis, pool, small_tiles):
    store = lumitexels_mod.extract_lumitexels(capture, size=SIZE, progress=False)
    assert store.n_tiles > IN_FLIGHT_PER_SLOT * pool.n_slots  # more tiles than are ever in flight
    local = _fit(capture, basis, None)
    dask = _fit(capture, basis, pool)
    assert pool.n_slots == 2
    for name in ("coeffs", "albedo", "normal", "translucency"):
        a, b = getattr(local.model, name), getattr(dask.model, name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    assert np.array_equal(local.sample, dask.sample)
    assert np.array_equal(local.sample_coeffs, dask.sample_coeffs, equal_nan=True)  # the full-basis NNLS
    np.testing.assert_array_equal(local.model.basis.tables, dask.model.basis.tables)
    assert local.residual_full == dask.residual_full and local.residual_nmf == dask.residual_nmf
    assert local.counts == dask.counts
    assert np.count_nonzero(local.model.coeffs) > 0.5 * local.model.coeffs.size  # a real fit was compared


def test_map_tiles_keeps_the_order_and_raises_worker_errors(pool):
    items = [int(v) for v in np.random.default_rng(0).integers(1, 100, 25)]  # > the 6 tasks in flight
    got = list(map_tiles(resolve_workers, items, scheduler=pool))
    assert [t for t, _ in got] == items and [r for _, r in got] == items
    with pytest.raises(InputError, match="workers must be >= 1"):  # raised on a worker, typed here
        list(map_tiles(resolve_workers, [3, 0, 4], scheduler=pool))
    assert list(map_tiles(resolve_workers, [2, 7], scheduler=None)) == [(2, 2), (7, 7)]


def test_large_tiles_travel_as_data(pool):
    """A 24 MB tile is scattered, not put in the task graph (distributed's UserWarning is an error here)."""
    tiles = [np.full(3_000_000, float(k)) for k in range(3)]
    got = [r for _, r in map_tiles(np.sum, tiles, scheduler=pool)]
    assert got == [0.0, 3e6, 6e6]


@pytest.mark.parametrize("address, problem", [
    ("tcp://127.0.0.1:1", "no answer within 1 s"),   # nothing listens on port 1
    ("nonsense", "not a scheduler address"),
    ("foo://host:8786", "not a scheduler address"),
])
def test_bad_scheduler_address_is_a_typed_error(address, problem):
    with pytest.raises(InputError, match=problem) as exc:
        TilePool(address, connect_timeout=1.0)
    assert address in str(exc.value)


def test_bad_scheduler_values():
    with pytest.raises(InputError, match="scheduler must be"):
        TilePool(8786)
    with pytest.raises(InputError, match="worker processes must be a positive integer"):
        TilePool("processes:many")


def test_cli_bad_scheduler_is_one_line_error(tmp_path, capsys):
    code = main(["fit", str(tmp_path / "no_capture"), str(tmp_path / "out"), "--scheduler", "nonsense"])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR and "Traceback" not in err
    assert err.count("\n") == 1 and "'nonsense'" in err and "not a scheduler address" in err
