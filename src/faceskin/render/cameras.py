"""A render's default camera and lights given as text: what ``faceskin render`` and the demo frame a face with.

:func:`default_camera` places an OpenCV pinhole camera (ARCHITECTURE.md
conventions) in front of the face; :func:`light_from_text` reads the
command line's ``x,y,z[:I]`` / ``x,y,z:r,g,b`` point lights (mm).
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError
from faceskin.model.calibration import Camera, Light
from faceskin.rig.dome import look_at

__all__ = ["default_camera", "face_target", "light_from_text", "require_outside", "vector_from_text"]


def vector_from_text(text: str, what: str, n: int = 3) -> np.ndarray:
    """``"x,y,z"`` -> a float array of ``n`` entries; an :class:`InputError` naming ``what`` otherwise."""
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {text!r}") from None
    if v.shape != (n,):
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {text!r}")
    if not np.isfinite(v).all():
        raise InputError(f"{what}: expected finite numbers, got {text!r}")
    return v


def light_from_text(text: str) -> Light:
    """``x,y,z`` (mm) or ``x,y,z:I`` or ``x,y,z:r,g,b`` -> a point Light.

    Without an intensity the light gives an irradiance of ~1 at the head
    centre (the origin): ``I = |p|^2``.

    >>> light_from_text("0,0,500:2").intensity.tolist()
    [2.0, 2.0, 2.0]
    """
    pos_text, _, inten_text = text.partition(":")
    pos = vector_from_text(pos_text, "--light position")
    dist2 = float(pos @ pos)
    if inten_text:
        parts = inten_text.split(",")
        inten = (np.full(3, float(vector_from_text(parts[0], "--light intensity", 1)[0])) if len(parts) == 1
                 else vector_from_text(inten_text, "--light intensity"))
        if (inten < 0).any():
            raise InputError(f"--light intensity: must be >= 0, got {inten_text!r}")
    else:
        inten = np.full(3, dist2)  # irradiance ~1 at the head centre
    return Light(position=pos, intensity=inten)


MIN_FACING_AREA = 0.02
"""Fraction of the mesh's area that must face an eye or a light (see :func:`require_outside`): from the head's
centre about 0.7 % of a face mask's area (its rim) faces the point, from 700 mm in front about 76 %."""


def require_outside(mesh, point, what: str) -> None:
    """Refuse an eye or a point light that no skin faces (an :class:`InputError` naming ``what``).

    From inside the head (``0,0,0`` for a face in mm) or behind a face mask,
    (nearly) every triangle turns its outer side away from the point: a camera
    there sees the back of the skin or nothing and a light lights nothing, and
    the black image would read as a result. Refused: a point inside the mesh's
    bounding box, or one that the outer side (right-hand rule, as the renderer
    uses) of less than :data:`MIN_FACING_AREA` of the mesh's area faces.
    """
    p = np.asarray(point, dtype=np.float64)
    v = mesh.vertices[mesh.faces]
    n2 = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # |n2| = 2 * area
    facing = np.einsum("ij,ij->i", p[None] - v.mean(axis=1), n2) > 0
    total = float(np.linalg.norm(n2, axis=1).sum())
    frac = float(np.linalg.norm(n2[facing], axis=1).sum()) / total if total > 0 else 0.0
    inside = bool(np.all(p >= mesh.vertices.min(axis=0)) and np.all(p <= mesh.vertices.max(axis=0)))
    if inside or frac < MIN_FACING_AREA:
        raise InputError(f"{what}: no skin faces the point {p.tolist()} mm ({100 * frac:.2g} % of the surface does; "
                         f"it is inside or behind the head): the image would be black")


def face_target(model) -> np.ndarray:
    """The point :func:`default_camera` looks at: 60 mm behind the frontmost vertex (the nose tip of a face towards +z)."""
    v = model.mesh.vertices
    return v[np.argmax(v[:, 2])] - np.array([0.0, 0.0, 60.0])


def default_camera(model, size: int, *, eye=None, face_mm: float = 260.0) -> Camera:
    """A camera 700 mm in front of the face (or at ``eye``) framing a ``face_mm`` tall region.

    It looks at a point 60 mm behind the frontmost vertex (the nose tip on a
    face looking towards +z), so busts and whole heads are framed on the face.
    """
    target = face_target(model)
    eye = target + np.array([0.0, 0.0, 700.0]) if eye is None else np.asarray(eye, float)
    r, t = look_at(eye, target)
    f = size * np.linalg.norm(eye - target) / face_mm
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size, name="render")
