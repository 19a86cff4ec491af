"""The paper's populations (Table 1) and faceskin's inclusive one, as face specs and as databases.

Weyrich et al. 2006 §10 analyse two datasets (PAPER.md §7, Table 1 of
``seed-paper.txt``):

* **A** -- one subject, a Caucasian man of 31, under the seven external
  conditions (normal, cold, hot, sweat, lotion, makeup, powder). Here the
  seven faces share one seed, so they are one person (the same head, the
  same skin features and chromophores) and differ only by what the
  condition changes (:mod:`faceskin.synth.traits`).
* **B** -- 87 people, in the six rows of Table 1:

  ====  =========  ==============  ======  =====
  n     condition  group           gender  ages
  ====  =========  ==============  ======  =====
  50    normal     Caucasian       male    13-59
  5     normal     Caucasian       female  24-55
  6     lotion /   Caucasian       female  23-56
        makeup
  20    normal     Asian           male    22-74
  4     normal     Asian           female  22-65
  2     lotion /   Asian           female  24-30
        makeup
  ====  =========  ==============  ======  =====

  Ages are drawn uniformly (integers) within a row's range; a row's
  "lotion / makeup" faces alternate between the two. ``n_faces`` below 87
  takes a stratified subset: each row its share ``n_faces * count / 87`` by
  the largest remainder (Hamilton) rule, every row at least one face when
  ``n_faces >= 6`` (24 faces: 14, 1, 2, 5, 1, 1).
* **inclusive** -- beyond the paper, which had no dark skin: Fitzpatrick
  types I-VI in equal numbers (``n_faces`` a multiple of 6 is exact; the
  remainder goes to the first types), genders alternating within a type,
  conditions cycling through all seven, ages uniform in 13-80.

Every face's seed comes from the build's ``seed`` and its index alone
(:func:`face_seed`), and its face id from its dataset and index, so the same
call gives the same specs anywhere; the database itself is written by
:func:`faceskin.experiments.faces.build_faces` (one task a face, in this
process or on a cluster, resumable).
"""

from __future__ import annotations

import os

import numpy as np

from faceskin.errors import InputError
from faceskin.experiments.faces import FaceBuildOptions, FaceRecord, FaceSpec, build_faces
from faceskin.synth.traits import CONDITIONS, SKIN_TYPES, Traits

__all__ = ["DATASETS", "DATASET_A_SUBJECT", "TABLE1_B", "build_population", "dataset_specs", "face_seed"]

DATASETS = ("A", "B", "inclusive")

DATASET_A_SUBJECT = Traits(31, "male", "caucasian")
"""Dataset A's one person (Table 1): a Caucasian man of 31."""

TABLE1_B = (
    (50, ("normal",), "caucasian", "male", (13, 59)),
    (5, ("normal",), "caucasian", "female", (24, 55)),
    (6, ("lotion", "makeup"), "caucasian", "female", (23, 56)),
    (20, ("normal",), "asian", "male", (22, 74)),
    (4, ("normal",), "asian", "female", (22, 65)),
    (2, ("lotion", "makeup"), "asian", "female", (24, 30)),
)
"""Dataset B, Table 1: (count, conditions, group, gender, (youngest, oldest))."""

_INCLUSIVE_AGES = (13, 80)
_INCLUSIVE_DEFAULT = 42  # 7 per Fitzpatrick type


def face_seed(seed: int, index: int) -> int:
    """The seed of the ``index``-th face of a build seeded ``seed`` (``SeedSequence([seed, index])``, 31 bits)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] >> 1)


def dataset_specs(dataset: str, n_faces: int | None = None, *, seed: int = 0) -> list[FaceSpec]:
    """The faces of ``dataset`` (module docstring) as :class:`FaceSpec` items.

    Parameters
    ----------
    dataset : {"A", "B", "inclusive"}
    n_faces : int, optional
        How many: A has 7 (a smaller number takes the first conditions), B 87
        (fewer: a stratified subset), inclusive 42 by default (any number >= 1).
    seed : int, optional
        The build's seed (non-negative).

    Raises
    ------
    InputError
        An unknown dataset, a bad count or seed.
    """
    if dataset not in DATASETS:
        raise InputError(f"dataset must be one of {DATASETS}, got {dataset!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    full = {"A": len(CONDITIONS), "B": sum(r[0] for r in TABLE1_B), "inclusive": _INCLUSIVE_DEFAULT}[dataset]
    n = full if n_faces is None else n_faces
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 or (dataset != "inclusive" and n > full):
        most = "" if dataset == "inclusive" else f" and at most {full}"
        raise InputError(f"dataset {dataset}: the number of faces must be at least 1{most}, got {n_faces!r}")
    n = int(n)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7AB1E1]))
    if dataset == "A":
        s = face_seed(seed, 0)  # one person: one seed for all seven conditions
        return [FaceSpec(f"a-{c}", Traits(DATASET_A_SUBJECT.age, DATASET_A_SUBJECT.gender,
                                          DATASET_A_SUBJECT.skin_type, c), s) for c in CONDITIONS[:n]]
    specs = []
    if dataset == "B":
        for row, count in zip(TABLE1_B, _stratified([r[0] for r in TABLE1_B], n)):
            _, conditions, group, gender, (lo, hi) = row
            for j in range(count):
                age = int(rng.integers(lo, hi + 1))
                traits = Traits(age, gender, group, conditions[j % len(conditions)])
                specs.append(FaceSpec(f"b{len(specs):03d}", traits, face_seed(seed, len(specs))))
        return specs
    per_type = [n // len(SKIN_TYPES) + (1 if k < n % len(SKIN_TYPES) else 0) for k in range(len(SKIN_TYPES))]
    for k, skin in enumerate(SKIN_TYPES):
        for j in range(per_type[k]):
            age = int(rng.integers(_INCLUSIVE_AGES[0], _INCLUSIVE_AGES[1] + 1))
            # the condition cycles with the face's index in the dataset, so every type sees every condition
            traits = Traits(age, ("male", "female")[j % 2], skin, CONDITIONS[(len(specs)) % len(CONDITIONS)])
            specs.append(FaceSpec(f"i{len(specs):03d}", traits, face_seed(seed, len(specs))))
    return specs


def _stratified(counts: list[int], n: int) -> list[int]:
    """``n`` split over rows of ``counts`` in proportion (largest remainder), each row >= 1 when ``n >= len(counts)``."""
    total = sum(counts)
    if n >= total:
        return list(counts)
    quota = [n * c / total for c in counts]
    take = [int(q) for q in quota]
    order = sorted(range(len(counts)), key=lambda i: (-(quota[i] - take[i]), i))
    for i in order[:n - sum(take)]:
        take[i] += 1
    if n >= len(counts):  # an empty row borrows a face from the row with the most
        for i in range(len(counts)):
            if take[i] == 0:
                take[max(range(len(counts)), key=lambda j: (take[j], -j))] -= 1
                take[i] = 1
    return take


def build_population(root: str | os.PathLike, dataset: str, *, n_faces: int | None = None,
                     options: FaceBuildOptions | None = None, seed: int = 0, scheduler=None,
                     progress: bool = True) -> list[FaceRecord]:
    """Build (or resume) the database of ``dataset`` at ``root`` (:func:`dataset_specs` + :func:`build_faces`).

    ``options.via`` chooses the path: ``"capture"`` photographs each face in
    the virtual dome and fits it (how a lab with a dome builds its database),
    ``"ground-truth"`` writes the synthetic models as they are. Faces already
    in ``root`` are skipped (and said so); the same ``seed`` gives the same
    database, byte for byte, wherever it is built.
    """
    specs = dataset_specs(dataset, n_faces, seed=seed)
    return build_faces(specs, root, options, scheduler=scheduler, progress=progress)
