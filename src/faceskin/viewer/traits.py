"""A face database's traits in the web viewer (``faceskin view MODEL --db DB``): the page's trait sliders.

The sliders move the face as ``faceskin edit --db DB --trait NAME=W`` does
(PAPER.md §11, :func:`faceskin.edit.apply.edit_face`, region ``all``), with
the weights checked the same way (:func:`~faceskin.analysis.trait_vectors.check_trait_weights`:
each ``w`` in [-1, 1], ``sum |w| <= 1``):

* **surface BRDF**, in the page's shader: the coefficient change is linear in
  the weights, ``d(w) = sum_t w_t d_t`` with ``d_t`` the change of one trait
  at weight 1 (:func:`faceskin.edit.brdf.coefficient_change`), so the page
  gets the ``d_t`` once (:attr:`ViewerTraits.deltas`, into ``scene.json``)
  and each frame blends ``c' = project(c + r d(w))`` per texel, ``r`` the
  edit region (the skin texels, :attr:`ViewerTraits.region`) and ``project``
  the editor's clamp at 0 and energy bound
  (:func:`faceskin.model.energy.energy_project`; the shader chunk
  ``edit_coefficients``, checked against the Python at start-up);
* **albedo**, on the server: :meth:`ViewerTraits.albedo` runs the editor's
  histogram matching (albedo only) and returns the map in the page's format
  (:func:`faceskin.viewer.assets.rgba16`); the page asks for it at
  ``/edit/albedo?TRAIT=W&...`` when a slider is released.

Everything is read at start-up from ``DB/analysis/traits.npz`` (written by
``faceskin analyze DB DB/analysis``) and checked against the model (the same
fit space, a basis that is the database's or an NMF basis over it, the
same map size); a request reads nothing from disk.
"""

from __future__ import annotations

import threading
import zipfile
import urllib.parse
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from faceskin.analysis.report import DB_TRAITS
from faceskin.analysis.trait_vectors import TraitVectors, check_trait_weights, read_trait_vectors
from faceskin.edit.apply import EditRequest, edit_face
from faceskin.edit.brdf import coefficient_change
from faceskin.edit.regions import face_regions_of
from faceskin.errors import FaceskinError, FileFormatError, InputError, MissingFileError
from faceskin.io.database import open_database
from faceskin.model.skin import SkinModel

__all__ = ["DB_TRAITS", "ViewerTraits", "open_traits", "query_weights"]

_CACHED_EDITS = 8


@dataclass(eq=False)
class ViewerTraits:
    """A database's traits checked against one model (module docstring).

    Attributes
    ----------
    model : SkinModel
    tv : TraitVectors
    names : list of str, the traits, in the database's order
    deltas : (T, n_basis) float64, each trait's coefficient change at weight 1
    region : (S, S) float64, the edit region's weight (1 on the skin texels, 0 elsewhere)
    """

    model: SkinModel
    tv: TraitVectors
    names: list
    deltas: np.ndarray
    region: np.ndarray
    _edits: OrderedDict = field(default_factory=OrderedDict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def albedo(self, weights: dict) -> np.ndarray:
        """The albedo ``(S, S, 3)`` float32 of ``faceskin edit`` with these weights, albedo only (cached)."""
        w = {t: v for t, v in check_trait_weights(weights, self.names).items() if v != 0}
        key = tuple(sorted(w.items()))
        with self._lock:  # one edit at a time (each uses the CPU fully); a repeated request is served from memory
            if key not in self._edits:
                req = EditRequest(traits=w, albedo=True, brdf=False, translucency=False)
                self._edits[key] = edit_face(self.model, self.tv, req).model.albedo
                while len(self._edits) > _CACHED_EDITS:
                    self._edits.popitem(last=False)
            self._edits.move_to_end(key)
            return self._edits[key]


def open_traits(db, model: SkinModel) -> ViewerTraits:
    """The traits of the database ``db`` for ``model``; one :class:`~faceskin.errors.FaceskinError` naming the problem.

    Refused: no database at ``db``, no ``DB/analysis/traits.npz``, a database
    whose basis, fit space or map size does not match the model's.
    """
    db = Path(db)
    open_database(db)  # missing or not a database: its own error, naming database.json
    path = db / DB_TRAITS
    if not path.is_file():
        raise MissingFileError(path, f"the database has no trait vectors: run `faceskin analyze {db} {path.parent}`")
    try:
        tv = read_trait_vectors(path)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:  # not an .npz at all (its format errors are InputError)
        if isinstance(exc, FaceskinError):
            raise
        raise FileFormatError(path, f"not a trait-vector file ({exc})") from None
    if not tv.names:
        raise InputError(f"{path}: the database has no traits")
    size = int(tv.meta.get("map_size", model.size))
    if size != model.size:
        raise InputError(f"the model's maps are {model.size}^2, the database's {size}^2: the albedo edits need both alike")
    try:
        deltas = np.stack([coefficient_change(model, tv, {t: 1.0}) for t in tv.names])
    except InputError as exc:
        raise InputError(f"--db {db}: {exc}") from None
    region = face_regions_of(model).mask("all").astype(np.float64)
    return ViewerTraits(model=model, tv=tv, names=list(tv.names), deltas=deltas, region=region)


def query_weights(query: str, names) -> dict:
    """``{trait: w}`` from a query string ``TRAIT=W&...``, checked (:func:`check_trait_weights`); InputError if bad."""
    pairs = urllib.parse.parse_qsl(query, keep_blank_values=True)
    out = {}
    for name, value in pairs:
        if name in out:
            raise InputError(f"trait {name!r} is given twice")
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"trait weight {name}={value!r} is not a number in [-1, 1]") from None
    return check_trait_weights(out, names)
