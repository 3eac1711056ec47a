"""The MakeHuman modifiers the corpus generator solves for, and those it draws at random.

A :class:`Control` is one solved or drawn parameter: a macro variable, or a
local modifier applied to the left and right twins alike.  The *solved*
controls (:data:`SOLVED`) are what the measurements pin: the generator finds
their values so that the body reproduces its twin's measurement vector.  The
*free* controls (:data:`FREE`) change the shape where no measurement looks
(limb fat against muscle at a given girth, buttock and breast shape, the
ethnic blend...): they are drawn at random and held, and the solved controls
then meet the measurements around them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Control:
    """One solved or drawn parameter: a macro variable or a (symmetric) local modifier.

    Attributes
    ----------
    name : str
    macro : str or None
        The macro variable it sets.
    local : tuple of str
        The local modifiers it sets to the same value (left and right twins).
    bounds : (float, float)
    spread : float
        Standard deviation of the random start (or draw) around ``centre``.
    centre : float
    """

    name: str
    macro: str | None = None
    local: tuple[str, ...] = ()
    bounds: tuple[float, float] = (-1.0, 1.0)
    spread: float = 0.25
    centre: float = 0.0


def _sym(name: str) -> tuple[str, ...]:
    return (f"l-{name}", f"r-{name}")


def _pair(stem: str) -> str:
    return f"{stem}-decr|incr"


def _local(stem: str, **kw) -> Control:
    """A control driving ``<stem>-decr|incr``."""
    return Control(stem.removeprefix("measure-"), local=(_pair(stem),), **kw)


def _both(stem: str, **kw) -> Control:
    """A control driving ``l-<stem>`` and ``r-<stem>`` together."""
    return Control(stem, local=tuple(_pair(s) for s in _sym(stem)), **kw)


# MakeHuman's arms are about a sixth shorter than ANSUR's acromion-radiale-
# stylion lengths for the same stature; its two arm-length targets are
# therefore extrapolated (linearly, up to 2.5 times their nominal size).
ARM_LIMIT = 2.5
# MakeHuman's heaviest bodies are lighter than many soldiers; its weight
# macro is extrapolated up to this value (1 is MakeHuman's maximum).
WEIGHT_LIMIT = 1.4
# The hand's targets stay within their nominal range: extrapolated to twice
# it (fingers shortened to -2 for most people: MakeHuman's hands are long for
# the survey's), the rigs' joint regressors, fitted within MakeHuman's
# ranges, put the little finger's last joint outside the skin on 16 of 40
# corpus bodies.
HAND_LIMIT = 1.0

def _girth(stem: str, **kw) -> Control:
    """A control scaling a limb section both ways (``l-``/``r-<stem>-scale-horiz`` and
    ``-depth`` together): its girth, not its shape."""
    mods = tuple(_pair(f"{side}-{stem}-scale-{axis}") for side in "lr"
                 for axis in ("horiz", "depth"))
    return Control(f"{stem}-girth", local=mods, **kw)


# Grouped by the measurements that pin them (the vocabulary's groups).
SOLVED: tuple[Control, ...] = (
    # Build: the macros, pulled towards a random start (see solver.make_subject).
    Control("height", macro="height", bounds=(0.0, 1.0), spread=0.0, centre=0.5),
    Control("weight", macro="weight", bounds=(0.0, WEIGHT_LIMIT), spread=0.15, centre=0.7),
    Control("muscle", macro="muscle", bounds=(0.0, 1.0), spread=0.15, centre=0.55),
    Control("proportions", macro="proportions", bounds=(0.0, 1.0), spread=0.15, centre=0.5),
    # Head and neck: breadth, length, height above the ears, face breadth;
    # the neck's girths and the shoulders' height below the head.
    _local("head-scale-horiz"), _local("head-scale-depth"), _local("head-scale-vert"),
    _local("head-fat"),
    _local("measure-neck-circ"),
    Control("neck-girth", local=(_pair("neck-scale-horiz"), _pair("neck-scale-depth"))),
    _local("measure-neck-height"),
    # Torso: girths, breadths and depths, the landmarks' heights, the back's length.
    _local("measure-shoulder-dist"),
    _both("upperarm-shoulder-muscle"),
    _local("measure-bust-circ"),
    _local("measure-frontchest-dist"),
    _local("measure-waist-circ"),
    _local("measure-hips-circ"),
    # A little belly, not a pregnancy: the heavy get it from the weight macro.
    _local("stomach-pregnant", bounds=(-1.0, 0.5), spread=0.15),
    _local("torso-scale-depth", spread=0.15),
    _local("torso-scale-horiz", spread=0.15),
    _local("torso-scale-vert", spread=0.15),
    _local("measure-napetowaist-dist"),
    _local("measure-waisttohip-dist"),
    Control("navel-height", local=("stomach-navel-down|up",)),
    Control("hip-waist", local=("hip-waist-down|up",)),
    _local("hip-scale-horiz"), _local("hip-scale-depth"), _local("hip-scale-vert"),
    _local("buttocks-volume"),
    # Arms and hands: MakeHuman's arms are short for their stature (ARM_LIMIT).
    _local("measure-upperarm-length", bounds=(-1.0, ARM_LIMIT)),
    _local("measure-lowerarm-length", bounds=(-1.0, ARM_LIMIT)),
    _local("measure-upperarm-circ"),
    _girth("lowerarm"),
    _local("measure-wrist-circ"),
    # MakeHuman's hands are long and narrow for the survey's (its wrist
    # crease sits ~1 cm up the forearm): hand length and breadth are missed
    # where these reach their bounds (HAND_LIMIT).
    _both("hand-scale", bounds=(-HAND_LIMIT, HAND_LIMIT)),
    _both("hand-fingers-length", bounds=(-HAND_LIMIT, HAND_LIMIT)),
    _both("hand-fingers-distance", bounds=(-HAND_LIMIT, HAND_LIMIT)),
    # Legs and feet.
    _local("measure-upperleg-height"),
    _local("measure-lowerleg-height"),
    _local("measure-thigh-circ"),
    _both("upperleg-fat"),
    _local("measure-knee-circ"),
    _local("measure-calf-circ"),
    _local("measure-ankle-circ"),
    _both("foot-scale-depth"), _both("foot-scale-horiz"), _both("foot-scale-vert"),
)
FEMALE_ONLY = (Control("cupsize", macro="cupsize", bounds=(0.0, 1.0), spread=0.15, centre=0.5),
               # The bust points' height (chest_height) moves with the breasts.
               Control("breast-height", local=("breast-trans-down|up",)))

# Details no measurement pins: drawn at random, then held while solving (the
# solved controls meet the measurements around them): fat against muscle at
# a given girth, the back's and chest's muscles, the torso's taper, the
# double chin, tone, the face's age, the underbust, the legs' alignment.
FREE: tuple[Control, ...] = tuple(
    [_both(n, spread=0.2) for n in (
        "upperarm-fat", "upperarm-muscle", "lowerarm-fat", "lowerarm-muscle",
        "upperleg-muscle", "lowerleg-fat", "lowerleg-muscle", "leg-valgus")]
    + [Control(n, local=(_pair(n),), spread=0.2) for n in (
        "torso-muscle-dorsi", "torso-muscle-pectoral", "torso-vshape", "neck-double",
        "stomach-tone", "pelvis-tone", "head-age", "measure-underbust-circ")]
)
FEMALE_FREE = (Control("firmness", macro="firmness", bounds=(0.0, 1.0), spread=0.2, centre=0.5),
               Control("breast-point", local=(_pair("breast-point"),), spread=0.3),
               Control("breast-dist", local=(_pair("breast-dist"),), spread=0.3))


def controls_for(sex: str) -> tuple[list[Control], list[Control]]:
    """The solved and the free controls of a sex's bodies."""
    solved = list(SOLVED) + (list(FEMALE_ONLY) if sex == "female" else [])
    free = list(FREE) + (list(FEMALE_FREE) if sex == "female" else [])
    return solved, free


def check_controls(local_modifiers) -> None:
    """Refuse a MakeHuman import that lacks a modifier some control drives.

    Raises
    ------
    ValueError
        Naming the missing modifiers (the import and this table out of step).
    """
    have = set(local_modifiers)
    missing = sorted({m for sex in ("male", "female") for c in sum(controls_for(sex), [])
                      for m in c.local if m not in have})
    if missing:
        raise ValueError(f"the MakeHuman import lacks {', '.join(missing)}: re-import it "
                         "(bodyshape-build import-makehuman)")


AGE_YOUNG, AGE_OLD = 25.0, 90.0  # MakeHuman's age 0.5 and 1.0


def age_modifier(age: float) -> float:
    """MakeHuman's age value for an age in years (adults: 25 y -> 0.5, 90 y -> 1)."""
    return float(np.clip(0.5 + 0.5 * (age - AGE_YOUNG) / (AGE_OLD - AGE_YOUNG), 0.5, 1.0))


def record() -> dict:
    """The controls as ``corpus.json`` records them: names, bounds, spreads, centres."""
    def rows(cs):
        return [[c.name, list(c.bounds), c.spread, c.centre] for c in cs]
    return {"solved_controls": rows(SOLVED), "female_solved_controls": rows(FEMALE_ONLY),
            "free_controls": rows(FREE), "female_free_controls": rows(FEMALE_FREE),
            "arm_length_target_limit": ARM_LIMIT, "weight_macro_limit": WEIGHT_LIMIT,
            "hand_target_limit": HAND_LIMIT}
