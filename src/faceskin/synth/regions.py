"""Smooth region masks of a face: forehead, nose, cheeks, lips, chin, eyes, neck, beard.

The ground-truth maps (:mod:`faceskin.synth.maps`) vary by region (redder
cheeks, nose and lips; darker eyelids; oilier forehead and nose; the beard
area of men). Each region is a smooth weight in [0, 1], a function of a
point's 3D distances to the face's landmarks
(:class:`~faceskin.synth.face.FaceLandmarks`), so it is the same at every map
size and on any mesh of the face.
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError
from faceskin.synth.face import FaceLandmarks

__all__ = ["REGIONS", "is_whole_head", "region_masks"]

REGIONS = ("forehead", "nose", "cheeks", "lips", "chin", "eyes", "neck", "beard")
"""Names of the smooth region masks (:func:`region_masks`)."""


def is_whole_head(mesh, landmarks: FaceLandmarks) -> bool:
    """Whether ``mesh`` wraps round the head: it reaches more than 1.5 face heights behind the nose tip.

    An ICT head (219 mm behind the tip, face height ~100 mm) does, a face
    mask or a front scan does not; the z factors of :func:`region_masks`
    apply to whole heads only (on a mask they would cut its own edges).
    """
    depth = float(landmarks.nose_tip[2] - np.asarray(mesh.vertices)[:, 2].min())
    return depth > 1.5 * max(landmarks.face_height, 30.0)


def region_masks(points, landmarks: FaceLandmarks, *, whole_head: bool = False) -> dict[str, np.ndarray]:
    """Smooth region weights of face points from their 3D distances to the landmarks.

    Lengths scale with ``k = landmarks.face_height / 98 mm`` (the eye-to-chin
    height of the default procedural face); ``g(d, s) = exp(-(d/s)^2)``,
    ``S(t) = 1 / (1 + exp(-t))``:

    ========  ==================================================================
    forehead  ``S((y - y_eye - 14k) / 4k) exp(-(x - x_mid)^2 / (2 (45k)^2))``, on a whole
              head (``whole_head``) times ``S((z - z_eye + 30k) / 6k)`` (its front only)
    nose      ``g(d_seg, 11k)``, ``d_seg`` the 3D distance to the segment from the
              nose tip to the nasion estimate ``(x_mid, y_eye - 4k, z_tip - 22k)``
    cheeks    ``max_side g(|p - cheek|, 24k)``
    lips      ``exp(-q^2)``, ``q`` the ellipsoidal distance to the mouth centre with
              semi-axes (half mouth width + 4k, 10k, 15k)
    chin      ``g(|p - chin|, 16k)``
    eyes      ``max_side g(|p - eye|, 13k)``
    neck      ``S((y_menton - y) / 5k)``, ``y_menton = y_below_chin + 8k``
    beard     ``S((y_top(x) - y) / 4k) S((y - y_menton + 45k) / 4k) (1 - lips) (1 - nose)``
              with ``dx = |x - x_mid|``, ``y_top = y_tip - 14k - 20k clip((dx - 18k) / 14k, 0, 1)
              + 1.2 max(dx - 50k, 0)`` (moustache, down to the mouth on the cheeks, up
              the sideburns), on a whole head times ``S((z - z_mouth + 60k) / 6k)`` (in front
              of the ears); the
              beard *geometry* -- the traits decide whether it grows
    ========  ==================================================================

    Parameters
    ----------
    points : (N, 3) array_like, mm
    landmarks : FaceLandmarks

    Returns
    -------
    dict of str -> (N,) float64 in [0, 1], keys :data:`REGIONS`
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not isinstance(landmarks, FaceLandmarks):
        raise InputError(f"landmarks must be a FaceLandmarks, got {type(landmarks).__name__}")
    lm = landmarks
    k = max(lm.face_height, 30.0) / 98.0
    x, y = p[:, 0], p[:, 1]
    eye_y = 0.5 * (lm.eye_left[1] + lm.eye_right[1])
    mid_x = 0.5 * (lm.eye_left[0] + lm.eye_right[0])

    def g(d, s):
        return np.exp(-((d / s) ** 2))

    def sig(t):
        return 0.5 * (1.0 + np.tanh(0.5 * t))  # logistic, overflow-free

    z = p[:, 2]
    eye_z = 0.5 * (lm.eye_left[2] + lm.eye_right[2])
    mouth_z = 0.5 * (lm.mouth_left[2] + lm.mouth_right[2])
    forehead = sig((y - eye_y - 14.0 * k) / (4.0 * k)) * np.exp(-((x - mid_x) ** 2) / (2.0 * (45.0 * k) ** 2))
    if whole_head:  # the front of the head only (not the crown or the back)
        forehead *= sig((z - eye_z + 30.0 * k) / (6.0 * k))
    tip = lm.nose_tip
    nasion = np.array([mid_x, eye_y - 4.0 * k, tip[2] - 22.0 * k])
    nose = g(_segment_distance(p, tip, nasion), 11.0 * k)
    cheeks = np.maximum(g(np.linalg.norm(p - lm.cheek_left, axis=1), 24.0 * k),
                        g(np.linalg.norm(p - lm.cheek_right, axis=1), 24.0 * k))
    mc = 0.5 * (lm.mouth_left + lm.mouth_right)
    half = 0.5 * float(np.linalg.norm(lm.mouth_left - lm.mouth_right))
    q = (((p - mc) / np.array([half + 4.0 * k, 10.0 * k, 15.0 * k])) ** 2).sum(axis=1)
    lips = np.exp(-(q ** 2))
    chin = g(np.linalg.norm(p - lm.chin, axis=1), 16.0 * k)
    eyes = np.maximum(g(np.linalg.norm(p - lm.eye_left, axis=1), 13.0 * k),
                      g(np.linalg.norm(p - lm.eye_right, axis=1), 13.0 * k))
    y_menton = lm.below_chin[1] + 8.0 * k
    neck = sig((y_menton - y) / (5.0 * k))
    dx = np.abs(x - mid_x)
    y_top = (tip[1] - 14.0 * k - 20.0 * k * np.clip((dx - 18.0 * k) / (14.0 * k), 0.0, 1.0)
             + 1.2 * np.maximum(dx - 50.0 * k, 0.0))
    beard = sig((y_top - y) / (4.0 * k)) * sig((y - y_menton + 45.0 * k) / (4.0 * k)) * (1.0 - lips) * (1.0 - nose)
    if whole_head:  # in front of the ears: not the nape
        beard *= sig((z - mouth_z + 60.0 * k) / (6.0 * k))
    return {"forehead": forehead, "nose": nose, "cheeks": cheeks, "lips": lips, "chin": chin,
            "eyes": eyes, "neck": neck, "beard": beard}


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3D distance of points ``p`` (N, 3) to the segment from ``a`` to ``b``."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
