"""What a capture lacks or gets wrong, counted and named: the "Bad input" report of lumitexel extraction.

:func:`bad_input_report` turns the extraction's tallies (images present, what
each camera sees, samples read and saturated per light, NaN samples per
image) into one warning line per problem and the counts of
``INPUT_COUNT_FIELDS``; it raises when no camera sees the scan or no sample
is left (:mod:`faceskin.fit.lumitexels`, "Bad input").
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import GeometryError, InputError
from faceskin.io.capture_bundle import image_relpath

__all__ = ["INPUT_COUNT_FIELDS", "NAN_WARN_FRACTION", "SATURATED_LIGHT_FRACTION", "bad_input_report",
           "check_rig_matches_images"]

NAN_WARN_FRACTION = 1e-3
"""A warning when more than this fraction of the samples read from images hit a NaN / Inf pixel."""
SATURATED_LIGHT_FRACTION = 0.5
"""A light with at least this fraction of its read samples saturated is named in a warning."""
INPUT_COUNT_FIELDS = ("n_missing_images", "n_missing_cameras", "n_missing_lights", "n_blind_cameras",
                      "n_saturated_lights")
"""The problems of the input :func:`bad_input_report` counts (``LumitexelStore.input_counts``)."""


def _names(items: list, limit: int = 4) -> str:
    """``a, b, c, d (+N more)``."""
    head = ", ".join(str(x) for x in items[:limit])
    return head + (f" (+{len(items) - limit} more)" if len(items) > limit else "")


def check_rig_matches_images(rig, present_keys, where) -> None:
    """Refuse a rig with a light or a camera that has no image at all (``faceskin fit``, before any work).

    ``present_keys``: the (camera, light) pairs that have an image file. A
    single missing image is a dropped frame, left out with a warning (and an
    error under ``--strict``); a light under which no camera took an image,
    or a camera with no image under any light, means that rig.json does not
    describe these images (issue 18: rig.json with more lights than images
    was fitted, "nothing useful", exit 0). Fitting pixels against the wrong
    lights' positions gives a wrong model without a sign of it, so this is an
    error that says how to proceed: list only the captured lights and
    cameras in rig.json (renumbering the images to match).

    Raises
    ------
    InputError
        Naming ``where``, the counts and the first lights / cameras without images.
    """
    n_cam, n_light = len(rig.cameras), len(rig.lights)
    present = np.zeros((n_cam, n_light), dtype=bool)
    for c, li in present_keys:
        present[c, li] = True
    if not present.any():
        return  # no image at all: the fit's own error ("no usable sample") says so
    gone_l = [li for li in range(n_light) if not present[:, li].any()]
    gone_c = [c for c in range(n_cam) if not present[c].any()]
    problems = []
    if gone_l:
        problems.append(f"{len(gone_l)} of its {n_light} lights have no image under any camera: "
                        + _names([f"{li} ({rig.lights[li].name!r})" for li in gone_l]))
    if gone_c:
        problems.append(f"{len(gone_c)} of its {n_cam} cameras have no image under any light: "
                        + _names([f"{c} ({rig.cameras[c].name!r})" for c in gone_c]))
    if problems:
        raise InputError(f"{where}: rig.json does not describe these images: " + "; ".join(problems)
                         + ". List only the captured lights and cameras in rig.json (a single missing image "
                           "is only a warning)")


def bad_input_report(rig, root, present, cam_ok, cam_in_frame, light_read, light_sat, image_nan, cnt, full_well):
    """Warnings and counts of the capture's problems (:mod:`faceskin.fit.lumitexels`, "Bad input"); raises when nothing is left.

    ``cam_ok[c]``: surfels camera ``c`` sees cleanly (-1: it has no image);
    ``cam_in_frame[c]``: facing surfels that project into its frame;
    ``light_read`` / ``light_sat``: samples read / saturated per light;
    ``image_nan``: NaN samples per (camera, light) image.
    """
    where = f"{root}: " if root is not None else ""
    n_cam, n_light = present.shape
    msgs: list[str] = []
    out = dict.fromkeys(INPUT_COUNT_FIELDS, 0)
    # -- missing images
    n_missing = int((~present).sum())
    out["n_missing_images"] = n_missing
    if n_missing:
        gone_c = [c for c in range(n_cam) if not present[c].any()]
        gone_l = [li for li in range(n_light) if not present[:, li].any()]
        out["n_missing_cameras"], out["n_missing_lights"] = len(gone_c), len(gone_l)
        loose = [str(image_relpath(c, li)) for c, li in zip(*np.nonzero(~present), strict=True)
                 if c not in gone_c and li not in gone_l]
        msg = f"{where}{n_missing} of {n_cam * n_light} images missing; their samples are left out"
        if gone_c:
            msg += "; no image of camera(s) " + _names([f"{c} ({rig.cameras[c].name!r})" for c in gone_c])
        if gone_l:
            msg += "; no image under light(s) " + _names([f"{li} ({rig.lights[li].name!r})" for li in gone_l])
        if loose:
            msg += "; missing " + _names(loose)
        msgs.append(msg)
    # -- cameras that see nothing
    looked = cam_ok >= 0
    blind = np.flatnonzero(cam_ok == 0)
    out["n_blind_cameras"] = int(blind.size)
    for c in blind:
        msgs.append(f"{where}camera {c} ({rig.cameras[c].name!r}) sees no surfel of the scan "
                    f"({int(cam_in_frame[c])} in its frame, none unoccluded with a clean footprint): its images "
                    "are not used; check its pose in rig.json")
    if looked.any() and blind.size == int(looked.sum()):
        raise GeometryError(f"{where}no camera sees the scan (rig.json poses or mesh.ply units wrong?): "
                            f"{blind.size} camera(s) with images, none sees a surfel")
    # -- saturated lights
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(light_read > 0, light_sat / np.maximum(light_read, 1), 0.0)
    hot = np.flatnonzero((light_read > 0) & (frac >= SATURATED_LIGHT_FRACTION))
    out["n_saturated_lights"] = int(hot.size)
    for li in hot:
        how = "every one" if light_sat[li] == light_read[li] else f"{100 * frac[li]:.0f} %"
        msgs.append(f"{where}light {li} ({rig.lights[li].name!r}) is saturated: {how} of its {int(light_read[li])} "
                    f"samples at or above full_well {full_well:g} are left out")
    # -- NaN / Inf pixels
    n_nan = int(cnt.n_nan.sum())
    n_read = int(cnt.n_samples.sum()) + n_nan + int(cnt.n_saturated.sum())
    if n_nan and n_nan > NAN_WARN_FRACTION * n_read:
        worst = sorted(image_nan.items(), key=lambda kv: (-kv[1], kv[0]))
        msgs.append(f"{where}{n_nan} samples ({100 * n_nan / n_read:.2g} % of those read) fall on NaN/Inf pixels "
                    "and are left out; most in " + _names([f"{image_relpath(*k)} ({v})" for k, v in worst], 3))
    # -- nothing left
    if int(cnt.n_samples.sum()) == 0:
        tot = cnt.totals()
        raise InputError(f"{where}no usable sample: of {tot['n_candidates']} candidate (surfel, camera, light) "
                         f"pairs {tot['n_saturated']} are saturated, {tot['n_nan']} NaN/Inf, "
                         f"{tot['n_out_of_frame']} out of frame, {tot['n_occluded']} occluded, "
                         f"{tot['n_edge']} at an edge")
    return msgs, out
