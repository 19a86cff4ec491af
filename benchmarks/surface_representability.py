"""How well the model's surface term can represent the virtual world's oil layer, by the form of its Fresnel factor.

The ground truth's surface (``faceskin.synth.surface``) is an oil layer: GGX
with its own Fresnel ``F(1.42, wi.h)`` and a forward lobe. The paper's
surface term is ``Fr(1.3, n.wi) fs`` with ``fs`` a non-negative mix of the
basis (PAPER.md §1); the default basis's microfacet lobes carry their own
``F(eta_k, wi.h)``, so today the incident Fresnel appears twice. For 3,000
random direction pairs (both cosines >= 0.1, seed 0) this script fits the
oil layer's ``R cos_i`` of three roughnesses by NNLS (scipy) over all 59
lobes of the default basis (analytic, not tabulated) in four model forms,
and prints the relative RMS error of the best fit: the bound below which no
fit of that model form can go, whatever the data.

    .venv/bin/python benchmarks/surface_representability.py      # ~10 s
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from faceskin.model.fresnel import fresnel_reflectance
from faceskin.model.library import evaluate_lobe, library_specs
from faceskin.synth.surface import oil_lobe_specs, oil_weights

MICROFACET = ("ggx", "beckmann", "ward", "vcavity", "gtr1")


def hemisphere(rng, n):
    u, v = rng.random(n), rng.random(n)
    ct = 0.1 + 0.9 * u
    st = np.sqrt(1.0 - ct ** 2)
    return np.stack([st * np.cos(2 * np.pi * v), st * np.sin(2 * np.pi * v), ct], 1)


def main() -> None:
    rng = np.random.default_rng(0)
    wi, wo = hemisphere(rng, 3000), hemisphere(rng, 3000)
    ci = wi[:, 2]
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    cos_d = np.einsum("ij,ij->i", wi, h)
    specs = library_specs()
    lobes = np.stack([evaluate_lobe(s, wi, wo) for s in specs], 1)
    own_f = np.stack([fresnel_reflectance(cos_d, s.params[1]) if s.family in MICROFACET else np.ones_like(ci)
                      for s in specs], 1)
    fr = fresnel_reflectance(ci, 1.3)[:, None]
    forms = {"Fr(1.3, n.wi) fs, lobes with their own F (the paper's form, faceskin's default basis)": fr * lobes,
             "fs alone, lobes with their own F(wi.h) (faceskin's surface option)": lobes,
             "Fr(1.3, n.wi) fs, Fresnel-free microfacet lobes": fr * lobes / own_f,
             "fs alone, Fresnel-free microfacet lobes": lobes / own_f}
    oil = np.stack([evaluate_lobe(s, wi, wo) for s in oil_lobe_specs()], 1)
    roughness = (0.2, 0.3, 0.45)
    rows = {name: [] for name in forms}
    for a in roughness:
        y = oil @ oil_weights(np.array([a]), np.array([1.0]))[0] * ci
        for name, f in forms.items():
            m = f * ci[:, None]
            x, _ = nnls(m, y, maxiter=5000)
            rows[name].append(np.linalg.norm(m @ x - y) / np.linalg.norm(y))
    base = rows[next(iter(rows))]
    print("| model form | " + " | ".join(f"oil roughness {a}" for a in roughness) + " | vs the paper's form |")
    print("| --- | " + " | ".join("---:" for _ in roughness) + " | ---: |")
    for name, errs in rows.items():
        ratio = np.mean(np.array(errs) / np.array(base))
        print(f"| {name} | " + " | ".join(f"{100 * e:.1f} %" for e in errs) + f" | {ratio:.2f} |")


if __name__ == "__main__":
    main()
