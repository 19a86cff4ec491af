"""The virtual face-scanning dome: a ground-truth SkinModel photographed through a rig.

Every camera x light image is rendered by :class:`faceskin.render.Renderer`
(one engine for the dome and ``faceskin render``), photographed by the
simulated imager at each bracketed exposure and merged to HDR
(:mod:`faceskin.synth.sensor`); the contact sensor reads 1D scattering
profiles at the forehead, a cheek and below the chin. The result is a
``CaptureBundle`` with the ground truth in ``ground_truth/``.

Lights are the outer loop: the subsurface term (irradiance at the texture
surfels and its diffusion) is computed once per light and looked up by all
cameras; each camera's primary rays are traced once for the whole capture.
Only the radiance images are made (:meth:`Renderer.shade_radiance`). The
imager and the EXR writing of one light's images run on a pool of writer
threads while the next light renders (numba kernels, numpy's generators and
the OpenEXR write release the GIL). Each image draws its noise from its own
stream (:func:`image_rng`: numpy's ``SeedSequence(seed, spawn_key=(light,
camera))``), so the bytes depend on the seed only, not on which thread
photographs which image or in what order; the contact sensor draws from
``default_rng(seed)``. Images are stored PIZ-compressed (wavelet + Huffman,
lossless; on these noisy images both smaller and faster than ZIP).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from faceskin._progress import progress as progress_bar
from faceskin.errors import GeometryError, InputError
from faceskin.io.atomic import check_replaceable
from faceskin.io.capture_bundle import CAPTURE_MANIFEST, CaptureWriter, SensorProfile
from faceskin.model.calibration import Rig
from faceskin.model.skin import SkinModel
from faceskin.model.texture import sample_bilinear
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.synth.subject import physical_maps
from faceskin.synth.sensor import FIBRE_CORE_MM, FIBRE_DISTANCES_MM, ImagerModel, contact_profile, photograph

SENSOR_NOISE = 0.01  # relative, per fibre reading (HDR of 23 bracketed exposures)


@dataclass
class CaptureReport:
    """What a virtual capture did: counts and timings."""

    path: Path
    n_images: int
    n_saturated_pixels: int
    seconds: float


def _site_params(renderer: Renderer, position: np.ndarray, radius_mm: float = 2.0):
    """Albedo averaged over the sensor's footprint and the translucency at the site's texel."""
    irr = renderer.irradiance_points()
    s = irr["surfels"]
    d = np.linalg.norm(s.position - position[None], axis=1)
    k = int(np.argmin(d))
    near = d <= max(radius_mm, d[k])
    uv = s.uv[near]
    w = s.area[near]
    rd = (sample_bilinear(renderer.model.albedo, uv) * w[:, None]).sum(0) / w.sum()
    tr = sample_bilinear(renderer.model.translucency, s.uv[k:k + 1])[0]
    return s.position[k], s.normal[k], np.clip(rd, 1e-3, 0.99), tr


def contact_sensor_profiles(renderer: Renderer, sites: dict, *, rng: np.random.Generator) -> list[SensorProfile]:
    """Simulated contact-sensor profiles at named sites ``{name: (position, normal)}``."""
    out = []
    for name, (pos, _normal) in sites.items():
        p, n, rd, tr = _site_params(renderer, np.asarray(pos, dtype=np.float64))
        values = contact_profile(rd, tr, eta=renderer.eta, rng=rng, noise=SENSOR_NOISE,
                                 subsurface=renderer.model.subsurface)
        out.append(SensorProfile(location=name, position=p, normal=n, distances_mm=FIBRE_DISTANCES_MM.copy(),
                                 values=values, source_radius_mm=FIBRE_CORE_MM / 2.0,
                                 metadata={"noise_relative": SENSOR_NOISE, "fibre_core_mm": FIBRE_CORE_MM}))
    return out


def image_rng(seed: int, cam: int, light: int) -> np.random.Generator:
    """The imager's noise stream of image (``cam``, ``light``) of a capture seeded ``seed``.

    An independent child of ``SeedSequence(seed)`` (spawn key ``(light,
    cam)``), so that images can be photographed in any order, on any thread.
    """
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(light), int(cam))))


def virtual_capture(
    model: SkinModel,
    rig: Rig,
    out: str | os.PathLike,
    *,
    sites: dict | None = None,
    options: RenderOptions | None = None,
    imager: ImagerModel | None = None,
    seed: int = 0,
    progress: bool = True,
    half: bool = False,
    overwrite: bool = True,
) -> CaptureReport:
    """Photograph ``model`` with every camera under every light of ``rig``; write a CaptureBundle.

    Parameters
    ----------
    model : SkinModel
        Ground truth (written to ``ground_truth/``, with its physical parameter maps,
        :func:`faceskin.synth.subject.physical_maps`).
    rig : Rig
        Cameras and lights (mm). ``rig.full_well`` is set to the imager's
        saturation radiance and ``rig.exposures`` to its exposures.
    out : path
        The capture bundle directory (written atomically).
    sites : {name: (position, normal)}, optional
        Contact-sensor sites (default: none).
    options : RenderOptions, optional
        Default: texture-space subsurface (the fast path), trilinear BRDF lookups, 1 spp, the irradiance
        texels' sub-texel samples only where a texel spans more than a pixel
        (``irradiance_supersampling=None``, :meth:`faceskin.render.renderer.Renderer.supersampling`).
    imager : ImagerModel, optional
    seed : int
        Seeds the imager's and the contact sensor's noise (:func:`image_rng`): same seed, same bytes.
    overwrite : bool
        Whether an existing capture bundle at ``out`` may be replaced; anything
        else there is never replaced (checked before the rendering starts).
    """
    import time


    check_replaceable(out, manifest=CAPTURE_MANIFEST, overwrite=overwrite)
    t0 = time.perf_counter()
    options = options or RenderOptions(subsurface="texture", interpolation="trilinear", spp=1,
                                       irradiance_supersampling=None)
    imager = imager or ImagerModel()
    if not rig.cameras or not rig.lights:
        raise InputError("the rig needs at least one camera and one light")
    rig = replace(rig, exposures=list(imager.exposures), full_well=float(imager.saturation_radiance))
    rng = np.random.default_rng(seed)
    renderer = Renderer(model, options)
    views = []
    for cam in rig.cameras:
        try:
            views.append(renderer.view(cam))
        except GeometryError as exc:
            raise GeometryError(f"{cam.name}: {exc}") from None
    profiles = contact_sensor_profiles(renderer, sites or {}, rng=rng)
    n_sat = 0
    imager_meta = {f: getattr(imager, f) for f in imager.__dataclass_fields__}
    imager_meta["exposures"] = list(imager.exposures)
    meta = {"seed": int(seed), "subsurface": options.subsurface, "imager": imager_meta}
    n_workers = max(1, min(4, os.cpu_count() or 1))
    with CaptureWriter(out, rig, model.mesh, sensor=profiles, ground_truth=model, ground_truth_maps=physical_maps(model),
                       metadata=meta, half=half, overwrite=overwrite) as writer:
        with progress_bar("capture: lights", len(rig.lights), progress) as bar:

            def develop(ci, li, radiance):
                """Photograph and store one image (a writer thread); returns its saturated pixel count."""
                hdr, sat = photograph(radiance, imager, image_rng(seed, ci, li))
                writer.add_image(ci, li, hdr)
                return int(sat.sum())

            with ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="capture-writer") as pool:
                pending: list = []
                for li, light in enumerate(rig.lights):
                    images = renderer.shade_radiance(views, [light])
                    n_sat += sum(f.result() for f in pending)  # at most one light waits: bounded memory
                    if pending:
                        bar.advance()
                    pending = [pool.submit(develop, ci, li, img) for ci, img in enumerate(images)]
                    del images
                n_sat += sum(f.result() for f in pending)
                bar.advance()
    return CaptureReport(Path(out), len(rig.cameras) * len(rig.lights), n_sat, time.perf_counter() - t0)
