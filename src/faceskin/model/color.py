"""Colour constants and transfer functions shared by the whole package: one copy each.

* :data:`REC709_LUMINANCE` -- the luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B``
  of linear Rec. 709 / sRGB primaries (ITU-R BT.709-6, Table 3 item 3.2):
  the scalar a BRDF, an irradiance or a light's power is reduced to.
* :func:`srgb_encode` / :func:`srgb_decode` -- the sRGB opto-electronic
  transfer function and its inverse (IEC 61966-2-1)::

      V = 12.92 L                      for L <= 0.0031308
      V = 1.055 L^(1/2.4) - 0.055      otherwise
"""

from __future__ import annotations

import numpy as np

__all__ = ["REC709_LUMINANCE", "luminance", "srgb_decode", "srgb_encode"]

REC709_LUMINANCE = (0.2126, 0.7152, 0.0722)
"""Weights of linear R, G, B in the luminance (Rec. 709 primaries, D65)."""

_LINEAR_KNEE = 0.0031308  # IEC 61966-2-1: linear value where the two pieces meet
_ENCODED_KNEE = 0.04045  # 12.92 * 0.0031308, rounded as in the standard


def luminance(rgb) -> np.ndarray:
    """``Y`` of linear RGB values (last axis of length 3).

    >>> float(luminance([1.0, 1.0, 1.0]))
    1.0
    """
    return np.asarray(rgb, dtype=np.float64) @ np.asarray(REC709_LUMINANCE)


def srgb_encode(linear) -> np.ndarray:
    """sRGB OETF: linear [0, 1] -> encoded [0, 1] (float64; values clipped to [0, 1] first).

    >>> round(float(srgb_encode(0.5)), 4)
    0.7354
    """
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= _LINEAR_KNEE, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_decode(encoded) -> np.ndarray:
    """Inverse sRGB OETF: encoded [0, 1] -> linear [0, 1] (float64; values clipped to [0, 1] first).

    >>> round(float(srgb_decode(srgb_encode(0.25))), 12)
    0.25
    """
    v = np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0)
    return np.where(v <= _ENCODED_KNEE, v / 12.92, np.power((v + 0.055) / 1.055, 2.4))
