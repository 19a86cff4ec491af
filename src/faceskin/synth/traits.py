"""Traits of a synthetic subject and the appearance parameters they imply.

The paper's database (PAPER.md §7, Table 1) labels each face with binary
traits: age 13-74, male / female, Caucasian / Asian / Asian-subcontinental,
and one of seven conditions (normal, cold, hot, sweat, lotion, makeup,
powder). :class:`Traits` holds one subject's labels; skin type is given either
as a Fitzpatrick type (I-VI) or as one of the paper's groups.
:func:`appearance_parameters` turns traits and a seed into the numbers the
ground-truth maps are made of (:mod:`faceskin.synth.maps`): base chromophore
fractions, feature densities, wrinkle depths and the surface-BRDF
(oil layer) parameters.

Skin types and chromophores
---------------------------
Melanin volume fractions of the epidermis follow Jacques' ranges (light skin
1.3-6.3 %, moderately pigmented 11-16 %, darkly pigmented 18-43 %;
Jacques 1998) and Donner & Jensen 2006 §4; blood volume fractions of the
dermis 0.2-1 % (ibid.). The paper's groups map to representative types:
Caucasian -> II, Asian -> IV, Asian-subcontinental -> V.

=========  ========  ============  ===========  ============
type       C_m       freckles      pheomelanin  C_h (blood)
=========  ========  ============  ===========  ============
I          0.012     many (120)    0.45         0.0060
II         0.022     some (60)     0.35         0.0055
III        0.045     few (20)      0.30         0.0050
IV         0.090     rare (6)      0.25         0.0050
V          0.170     rare (3)      0.20         0.0045
VI         0.330     none          0.15         0.0045
=========  ========  ============  ===========  ============

Per subject, ``C_m`` and ``C_h`` vary lognormally by 15 % and 20 %
(seeded). Freckle counts are for the whole face before the seeded Poisson
draw, halved above 40 years.

Conditions (dataset A of the paper: one person under seven conditions)
------------------------------------------------------------------------
=========  ==============================  =====================================
condition  skin colour                     oil layer (specular)
=========  ==============================  =====================================
normal     --                              --
cold       blood x0.7, oxygenation 0.60    drier: strength x0.7, rougher x1.15
hot        blood x1.5, oxygenation 0.85,   sweatier: strength x1.4, smoother x0.85
           cheeks flushed (+60 % blood)
sweat      blood x1.2, flush +30 %         strength x2.0, smoother x0.7
lotion     --                              strength x2.2, smoother x0.65
makeup     detail x0.3, 55 % cover of an   moderate: strength x1.0, rougher x1.3,
           even tone 6 % lighter           region contrast halved
powder     detail x0.15, 70 % cover,       rough and weak: strength x0.35,
           10 % lighter                    roughness x2.0
=========  ==============================  =====================================

References
----------
.. [1] S. L. Jacques, "Skin optics", Oregon Medical Laser Center News, 1998,
   https://omlc.org/news/jan98/skinoptics.html
.. [2] C. Donner, H. W. Jensen, "A spectral BSSRDF for shading human skin",
   EGSR 2006, §4.
.. [3] T. B. Fitzpatrick, "The validity and practicality of sun-reactive
   skin types I through VI", Arch. Dermatol. 124 (1988).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from faceskin.errors import InputError

__all__ = [
    "AGE_RANGE",
    "CONDITIONS",
    "GENDERS",
    "GROUPS",
    "SKIN_TYPES",
    "AppearanceParams",
    "Traits",
    "appearance_parameters",
]

AGE_RANGE = (13, 80)
"""Ages a subject may have: the paper's database spans 13-74 (Table 1); faceskin's inclusive dataset 13-80."""
GENDERS = ("male", "female")
CONDITIONS = ("normal", "cold", "hot", "sweat", "lotion", "makeup", "powder")
SKIN_TYPES = ("I", "II", "III", "IV", "V", "VI")
GROUPS = {"caucasian": "II", "asian": "IV", "asian-subcontinental": "V"}
"""The paper's groups and the Fitzpatrick type each stands for here."""

# per Fitzpatrick type: melanin fraction, freckle count, pheomelanin share, blood fraction
_TYPE_TABLE = {
    "I": (0.012, 120.0, 0.45, 0.0060),
    "II": (0.022, 60.0, 0.35, 0.0055),
    "III": (0.045, 20.0, 0.30, 0.0050),
    "IV": (0.090, 6.0, 0.25, 0.0050),
    "V": (0.170, 3.0, 0.20, 0.0045),
    "VI": (0.330, 0.0, 0.15, 0.0045),
}
_ROMAN = {1: "I", 2: "II", 3: "III", 4: "IV", 5: "V", 6: "VI"}

# condition -> (blood factor, oxygenation, cheek flush, detail factor, cover, lightening,
#               specular strength factor, roughness factor, region contrast factor)
_CONDITION_TABLE = {
    "normal": (1.0, 0.75, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0),
    "cold": (0.7, 0.60, 0.0, 1.0, 0.0, 0.0, 0.7, 1.15, 1.0),
    "hot": (1.5, 0.85, 0.6, 1.0, 0.0, 0.0, 1.4, 0.85, 1.0),
    "sweat": (1.2, 0.78, 0.3, 1.0, 0.0, 0.0, 2.0, 0.70, 0.8),
    "lotion": (1.0, 0.75, 0.0, 1.0, 0.0, 0.0, 2.2, 0.65, 0.6),
    "makeup": (1.0, 0.75, 0.0, 0.3, 0.55, 0.06, 1.0, 1.30, 0.5),
    "powder": (1.0, 0.75, 0.0, 0.15, 0.70, 0.10, 0.35, 2.00, 0.3),
}


@dataclass(frozen=True)
class Traits:
    """The labels of one synthetic subject (PAPER.md §7-8).

    Parameters
    ----------
    age : int
        Years, in :data:`AGE_RANGE` ([13, 80]).
    gender : {"male", "female"}
    skin_type : str or int
        Fitzpatrick type ("I".."VI" or 1..6) or one of the paper's groups
        ("caucasian", "asian", "asian-subcontinental"); stored canonically
        (upper-case roman numeral or lower-case group name).
    condition : str
        One of :data:`CONDITIONS`.

    Examples
    --------
    >>> Traits(31, "male", "caucasian").fitzpatrick
    'II'
    """

    age: int = 31
    gender: str = "male"
    skin_type: str = "II"
    condition: str = "normal"

    def __post_init__(self):
        age = self.age
        if isinstance(age, bool) or not isinstance(age, (int, np.integer)) or not AGE_RANGE[0] <= age <= AGE_RANGE[1]:
            raise InputError(f"age must be an integer in [{AGE_RANGE[0]}, {AGE_RANGE[1]}] years, got {age!r}")
        object.__setattr__(self, "age", int(age))
        gender = str(self.gender).lower()
        if gender not in GENDERS:
            raise InputError(f"gender must be one of {GENDERS}, got {self.gender!r}")
        object.__setattr__(self, "gender", gender)
        object.__setattr__(self, "skin_type", _canonical_skin_type(self.skin_type))
        condition = str(self.condition).lower()
        if condition not in CONDITIONS:
            raise InputError(f"condition must be one of {CONDITIONS}, got {self.condition!r}")
        object.__setattr__(self, "condition", condition)

    @property
    def fitzpatrick(self) -> str:
        """The Fitzpatrick type ("I".."VI"); groups map through :data:`GROUPS`."""
        return GROUPS.get(self.skin_type, self.skin_type)

    @property
    def group(self) -> str | None:
        """The paper's group when the skin type was given as one, else None."""
        return self.skin_type if self.skin_type in GROUPS else None

    def to_dict(self) -> dict:
        """JSON-serialisable form (for provenance records)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Traits:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        if not isinstance(data, dict):
            raise InputError(f"traits must be a dict, got {type(data).__name__}")
        unknown = set(data) - {"age", "gender", "skin_type", "condition"}
        if unknown:
            raise InputError(f"unknown trait(s) {sorted(unknown)}; known: age, gender, skin_type, condition")
        return cls(**data)


@dataclass(frozen=True)
class AppearanceParams:
    """Per-subject numbers the ground-truth maps are built from (see the module tables).

    Attributes
    ----------
    melanin : float
        Base epidermal melanin volume fraction ``C_m``.
    haemoglobin : float
        Base dermal blood volume fraction ``C_h``.
    eumelanin_ratio, oxygenation : float
        ``beta``, ``gamma`` of :class:`faceskin.synth.chromophores.ChromophoreParams`.
    freckles : float
        Expected number of freckles on the face.
    moles : float
        Expected number of moles.
    pore_scale : float
        Pore size and visibility factor (grows with age).
    beard : float
        Beard strength in [0, 1] (0 for women): follicle density and stubble shadow.
    beard_density_per_mm2 : float
        Follicle density in the beard region at full strength (mm^-2).
    wrinkle_depth_mm : float
        Depth of the forehead lines and crow's feet; the nasolabial folds are 3x deeper.
    flush : float
        Extra blood in the cheeks, as a fraction (hot, sweat).
    detail : float
        Visibility of pores, freckles and moles (conditions: makeup, powder).
    cover : float
        Blend of the albedo towards an even tone (makeup, powder), in [0, 1).
    lightening : float
        How much lighter than the subject's median albedo that even tone is.
    specular_strength : float
        Multiplier of the oil layer's specular weight.
    specular_roughness : float
        Multiplier of the oil layer's microfacet roughness.
    region_contrast : float
        Multiplier of the forehead/nose vs cheek specular contrast.
    """

    melanin: float
    haemoglobin: float
    eumelanin_ratio: float
    oxygenation: float
    freckles: float
    moles: float
    pore_scale: float
    beard: float
    beard_density_per_mm2: float
    wrinkle_depth_mm: float
    flush: float
    detail: float
    cover: float
    lightening: float
    specular_strength: float
    specular_roughness: float
    region_contrast: float


def appearance_parameters(traits: Traits, rng: np.random.Generator) -> AppearanceParams:
    """The appearance numbers of a subject: trait tables (module docstring) with seeded variation.

    Parameters
    ----------
    traits : Traits
    rng : numpy.random.Generator
        Consumed in a fixed order (same seed, same result).

    Returns
    -------
    AppearanceParams
    """
    if not isinstance(traits, Traits):
        raise InputError(f"traits must be a Traits, got {type(traits).__name__}")
    cm, freckles, pheo, ch = _TYPE_TABLE[traits.fitzpatrick]
    blood_f, oxygenation, flush, detail, cover, lightening, spec_f, rough_f, contrast_f = \
        _CONDITION_TABLE[traits.condition]
    v = rng.normal(0.0, 1.0, size=8)
    age = traits.age
    # melanin and blood vary between people (lognormal, 15 % / 20 %)
    melanin = float(np.clip(cm * np.exp(0.15 * v[0]), 0.003, 0.45))
    haemoglobin = float(np.clip(ch * blood_f * np.exp(0.20 * v[1]), 0.001, 0.05))
    freckles = freckles * (0.5 if age > 40 else 1.0) * float(np.exp(0.5 * v[2]))
    moles = 2.0 + 4.0 * min(age, 50) / 50.0
    # pores enlarge with age (loss of elasticity); wrinkles start in the twenties
    pore_scale = float(np.clip(0.8 + 0.5 * (age - 13) / 61.0 + 0.08 * v[3], 0.5, 1.6))
    wrinkle = float(np.clip((age - 22) / 45.0, 0.0, 1.2)) * 0.12 * float(np.exp(0.2 * v[4]))
    if traits.gender == "male":
        beard = float(np.clip(0.85 + 0.1 * v[5], 0.5, 1.0)) if age >= 16 else float(np.clip((age - 12) / 5.0, 0.0, 1.0))
        density = 0.35  # ~35 follicles per cm^2 (facial hair: 20-70 per cm^2)
    else:
        beard = 0.0
        density = 0.0
    spec = spec_f * float(np.exp(0.15 * v[6]))
    rough = rough_f * float(np.exp(0.08 * v[7]))
    return AppearanceParams(
        melanin=melanin,
        haemoglobin=haemoglobin,
        eumelanin_ratio=1.0 - pheo,
        oxygenation=oxygenation,
        freckles=float(freckles),
        moles=float(moles),
        pore_scale=pore_scale,
        beard=beard,
        beard_density_per_mm2=density,
        wrinkle_depth_mm=wrinkle,
        flush=flush,
        detail=detail,
        cover=cover,
        lightening=lightening,
        specular_strength=spec,
        specular_roughness=rough,
        region_contrast=contrast_f,
    )


def _canonical_skin_type(value) -> str:
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if int(value) in _ROMAN:
            return _ROMAN[int(value)]
    elif isinstance(value, str):
        v = value.strip()
        if v.upper() in SKIN_TYPES:
            return v.upper()
        low = v.lower().replace("_", "-").replace(" ", "-")
        if low in GROUPS:
            return low
    raise InputError(
        f"skin_type must be a Fitzpatrick type (I-VI or 1-6) or one of {tuple(GROUPS)}, got {value!r}"
    )
