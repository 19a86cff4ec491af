"""``faceskin view MODEL --db DB``: the trait sliders' data, the albedo endpoint, a bad database, and the page in
real Chromium (a slider per trait; the BRDF blended in the shader; the albedo edited by the server)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from .conftest import http_get, open_page

TRAITS = ["cold", "hot", "lotion", "makeup", "normal", "powder", "sweat"]


def test_the_page_blends_what_the_editor_computes(trait_model):
    """The shader's rule, ``project(c + r sum_t w_t d_t)`` with the per-trait changes it is given, is the editor's
    BRDF edit (:func:`faceskin.edit.brdf.edit_coefficients` in edit_face's region) texel for texel; the energy
    bound binds here."""
    from faceskin.edit.brdf import edit_coefficients
    from faceskin.model.energy import energy_project

    model, traits = trait_model
    w = {"sweat": 0.5, "cold": -0.3}
    want, n_capped = edit_coefficients(model, traits.tv, w, region_weight=traits.region)  # as edit_face calls it
    d = sum(wt * traits.deltas[traits.names.index(t)] for t, wt in w.items())
    c = np.asarray(model.coeffs, dtype=np.float64) + traits.region[..., None] * d
    got, _ = energy_project(c, model.basis, eta=model.eta, surface_fresnel=model.surface_fresnel, exact=False)
    inside = traits.region > 0
    np.testing.assert_allclose(got[inside], want[inside], rtol=1e-6, atol=1e-6)
    assert np.array_equal(want[~inside], model.coeffs[~inside])  # outside the region: unchanged (the shader: r = 0)
    assert n_capped > 0


def test_assets_carry_the_traits_and_the_basis_they_touch(trait_model):
    from faceskin.viewer.assets import build_assets

    model, traits = trait_model
    a = build_assets(model, traits=traits)
    t = a.scene["traits"]
    assert t["names"] == traits.names == TRAITS
    touched = {model.basis.names[k] for k in np.flatnonzero(np.any(traits.deltas != 0, axis=0))}
    assert touched <= set(a.scene["basis"]["names"])
    g = a.scene["basis"]["groups"]
    assert len(a.files["energy_rows.bin"]) == t["n_energy"] * g * 16
    assert len(a.files["edit_region.bin"]) == model.size ** 2
    assert a.scene["checks"]["edit_coefficients"]["capped"] > 0  # the check exercises the energy projection


def test_albedo_endpoint_serves_the_editors_albedo(trait_server, trait_model):
    from faceskin.edit.apply import EditRequest, edit_face
    from faceskin.viewer.assets import rgba16

    model, traits = trait_model
    status, body = http_get(trait_server.port, "/edit/albedo?cold=0.6&sweat=-0.4")
    want = edit_face(model, traits.tv, EditRequest(traits={"cold": 0.6, "sweat": -0.4}, brdf=False,
                                                   translucency=False)).model.albedo
    assert status == 200 and body == rgba16(want)
    assert not np.array_equal(want, model.albedo)
    assert http_get(trait_server.port, "/edit/albedo")[1] == rgba16(model.albedo)  # no weights: the model's own


@pytest.mark.parametrize("query, words", [("cold=1.5", "outside [-1, 1]"), ("cold=0.6&sweat=0.6", "sum to 1.2"),
                                          ("tall=0.2", "unknown trait 'tall'"), ("cold=abc", "not a number"),
                                          ("cold=nan", "outside"), ("cold=0.1&cold=0.2", "twice")])
def test_albedo_endpoint_refuses_bad_weights_in_one_json_line(trait_server, query, words):
    status, body = http_get(trait_server.port, f"/edit/albedo?{query}")
    assert status == 400
    assert body.count(b"\n") == 0 and words in json.loads(body)["error"]


@pytest.mark.parametrize("path, code", [("/edit/../database.json", 400), ("/edit/albedo/../../analysis/traits.npz", 400),
                                        ("/edit/%2e%2e/database.json", 400), ("/edit/traits.npz", 404),
                                        ("/assets/traits.npz", 404), ("/assets/edit_region.bin/..", 400),
                                        ("/edit/", 404), ("/analysis/traits.npz", 404), ("/database.json", 404)])
def test_serves_nothing_of_the_database(trait_server, path, code):
    assert http_get(trait_server.port, path)[0] == code


def test_no_albedo_endpoint_without_a_database(server):
    assert http_get(server.port, "/edit/albedo?cold=0.1")[0] == 404


def _bad_db_cases(root, tmp_path, small_bundle):
    import shutil

    no_traits = tmp_path / "no_traits"
    shutil.copytree(root, no_traits)
    (no_traits / "analysis" / "traits.npz").unlink()
    garbled = tmp_path / "garbled"
    shutil.copytree(root, garbled)
    (garbled / "analysis" / "traits.npz").write_bytes(b"not a zip file")
    return {"missing": (tmp_path / "nowhere", "database.json is missing"),
            "not a database": (small_bundle, "database.json is missing"),
            "no traits": (no_traits, "faceskin analyze"),
            "not traits": (garbled, "not a trait-vector file")}


def test_a_bad_db_is_one_error_line_before_serving(a_db, trait_model, small_bundle, tmp_path, monkeypatch,
                                                    capsys):
    """Each bad ``--db`` in-process: exit 2, one ``faceskin: error:`` line, and the server never started."""
    import dataclasses

    from faceskin.cli.main import main
    from faceskin.io.model_bundle import write_model
    from faceskin.viewer import server as srv

    def never(*a, **k):
        raise AssertionError("the viewer started serving")

    monkeypatch.setattr(srv.ViewerServer, "__init__", never)
    model = trait_model[0]
    face, four = tmp_path / "face", tmp_path / "four"
    write_model(face, model)
    write_model(four, dataclasses.replace(model, basis=model.basis.subset([0, 1, 2, 3]),
                                          coeffs=np.ascontiguousarray(model.coeffs[..., :4])))
    cases = {k: (face, db, words) for k, (db, words) in _bad_db_cases(a_db[0], tmp_path, small_bundle).items()}
    cases["another basis"] = (four, a_db[0], "neither the database's full basis nor an NMF basis")
    # the viewer's own subject: its full basis and 128^2 maps are not this database's
    cases["another map size"] = (small_bundle, a_db[0], "maps are 128^2")
    cases["glb"] = (tmp_path / "x.glb", a_db[0], "--db needs a model bundle")
    for name, (bundle, db, words) in cases.items():
        rc = main(["view", str(bundle), "--db", str(db), "--no-browser", "--port", "0"])
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, (name, lines)
        assert len(lines) == 1 and lines[0].startswith("faceskin: error:") and words in lines[0], (name, lines)


@pytest.fixture(scope="module")
def trait_page(trait_server, browser):
    loaded = open_page(browser, trait_server.url, 128)
    yield loaded
    loaded.page.close()


def _slide(page, name: str, value: float, release: bool):
    """Drag trait ``name``'s slider to ``value`` (an ``input`` event) and, with ``release``, let go (``change``)."""
    page.eval_on_selector(f"input.trait[data-trait='{name}']",
                          "(el, [v, release]) => { el.value = String(v); el.dispatchEvent(new Event('input')); "
                          "if (release) el.dispatchEvent(new Event('change')); }", [value, release])


def _face_change(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute change (8-bit levels) over the face's pixels (those not the background colour in ``a``)."""
    face = np.abs(a - a[-1, -1]).sum(axis=-1) > 0
    return float(np.abs(b - a)[face].mean())


def test_trait_page_has_a_slider_per_trait_and_checks_the_blend(trait_page):
    """The sliders are the database's traits; the shader's edit_coefficients against the Python projection on 16
    texels (half of them past the energy bound). Measured (SwiftShader): 1.2e-7 of each texel's largest coefficient."""
    page = trait_page.page
    names = page.eval_on_selector_all("input.trait", "els => els.map(e => e.dataset.trait)")
    assert names == TRAITS
    checks = {c["name"]: c for c in page.evaluate("window.faceskin.checks")}
    assert checks["edit_coefficients"]["n"] == 16
    assert checks["edit_coefficients"]["max_rel_error"] < 3e-7
    assert trait_page.errors() == []


def test_moving_a_slider_blends_the_brdf_and_keeps_the_sum(trait_page):
    """The surface image: sweat at 0.6 changes it (measured 0.24 levels mean over the face at 128^2; the surface
    term is dim, ~2.5 levels); a second slider stops where sum |w| = 1; all weights 0: the model's own image."""
    page = trait_page.page
    page.evaluate("window.faceskin.setMode('surface')")
    before = trait_page.canvas_png()
    _slide(page, "sweat", 0.6, release=False)
    after = trait_page.canvas_png()
    _slide(page, "cold", -0.8, release=False)  # only 0.4 is left
    got = {n: float(page.input_value(f"input.trait[data-trait='{n}']")) for n in ("sweat", "cold")}
    assert page.evaluate("window.faceskin.setTraits({})") == dict.fromkeys(TRAITS, 0.0)
    back = trait_page.canvas_png()
    page.evaluate("window.faceskin.setMode('full')")
    assert got == {"sweat": 0.6, "cold": -0.4}
    assert _face_change(before, after) > 0.12
    assert float(np.abs(back - before).max()) == 0.0


def test_releasing_a_slider_edits_the_albedo_through_the_server(trait_page):
    """The subsurface image after cold at 1 is released: the server's albedo (measured 1.07 levels mean over the
    face at 128^2)."""
    page = trait_page.page
    page.evaluate("window.faceskin.setMode('subsurface')")
    before = trait_page.canvas_png()
    with page.expect_response(lambda r: "/edit/albedo?" in r.url) as info:
        _slide(page, "cold", 1.0, release=True)
    assert info.value.status == 200 and info.value.url.endswith("/edit/albedo?cold=1.0000")
    page.wait_for_function("document.getElementById('albedo-status').textContent.startsWith('albedo: edited')")
    after = trait_page.canvas_png()
    page.evaluate("window.faceskin.setTraits({}); window.faceskin.setMode('full'); window.faceskin.editAlbedo()")
    assert _face_change(before, after) > 0.5
    assert trait_page.errors() == []


def test_view_with_a_db_serves_the_traits(a_db, trait_model, tmp_path, monkeypatch, capsys):
    """``faceskin view FACE --db DB`` in-process up to the server: it gets the traits and assets built with them."""
    from faceskin.cli.main import main
    from faceskin.errors import FaceskinError
    from faceskin.io.model_bundle import write_model
    from faceskin.viewer import server as srv
    from faceskin.viewer.traits import ViewerTraits

    seen = {}

    def record(self, assets, **kw):
        seen.update(kw, assets=assets)
        raise FaceskinError("stopped before serving (test)")

    monkeypatch.setattr(srv.ViewerServer, "__init__", record)
    face = tmp_path / "face"
    write_model(face, trait_model[0])
    assert main(["view", str(face), "--db", str(a_db[0]), "--no-browser", "--port", "0"]) == 2
    assert "stopped before serving (test)" in capsys.readouterr().err
    assert isinstance(seen["traits"], ViewerTraits) and seen["traits"].names == TRAITS
    assert seen["assets"].scene["traits"]["names"] == TRAITS and "edit_region.bin" in seen["assets"].files
