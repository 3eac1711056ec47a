"""CAESAR-style landmark files (``.lnd``): survey scans' markers, named as ours where they coincide.

A survey scan (CAESAR and scanners following its conventions) comes with a
text file of the landmarks its measurers placed with stickers, in the
scan's frame and units (millimetres).  The file has a header (``KEY =
value`` lines) and then, after ``AUX =``, one landmark a line up to ``END
=``::

    AUX =
       1   0   0    87.6   -112.4   1601.0  Sellion
       5   0   0   -71.9    -19.8   1598.7  Rt. Tragion
      ...
    END =

an index, flag columns, x, y, z and the landmark's name (which may hold
spaces, dots and commas).  The reader takes the last three numbers before
the name as its position (every landmark line has the same columns); a landmark at exactly (0, 0, 0) is one the
measurers did not find, and is left out.

Only landmarks that are the same anatomical point as one of the template's
(:data:`CAESAR_TO_TEMPLATE`) are used; the others (the sellion,
infraorbitales, gonions, the anterior superior iliac spines, the humeral and
medial femoral epicondyles, the medial malleoli and so on) have no
counterpart on the template and are listed in the fit's notes.  The mapping
is documented in ``docs/FITTING.md``.

This reader was written from the format's description: no CAESAR file may
ship or be tested on here (its licence forbids it).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from bodyshape_app.core.errors import BodyShapeError, some_names
from bodyshape_app.core.readers import MiB, read_text, short_repr

#: A landmark file lists ~75 landmarks; a megabyte is tens of thousands.
LND_LIMIT = 1 * MiB

#: CAESAR landmark name (as in the survey's list; matched without regard to
#: case, dots, commas, hyphens and slashes) -> the template's landmark.
#: Only points that are the same anatomical landmark.
CAESAR_TO_TEMPLATE: dict[str, str] = {
    "Rt. Tragion": "tragion_right",
    "Lt. Tragion": "tragion_left",
    "Suprasternale": "suprasternale",
    "Cervicale": "cervicale",
    "Crotch": "crotch",
    "Rt. Thelion/Bustpoint": "bust_point_right",
    "Lt. Thelion/Bustpoint": "bust_point_left",
    "Rt. 10th Rib": "tenth_rib_right",
    "Lt. 10th Rib": "tenth_rib_left",
    "Rt. Iliocristale": "iliocristale_right",
    "Lt. Iliocristale": "iliocristale_left",
    "Rt. Trochanterion": "trochanterion_right",
    "Lt. Trochanterion": "trochanterion_left",
    "Rt. Acromion": "acromion_right",
    "Lt. Acromion": "acromion_left",
    "Rt. Olecranon": "olecranon_right",
    "Lt. Olecranon": "olecranon_left",
    "Rt. Radiale": "radiale_right",
    "Lt. Radiale": "radiale_left",
    "Rt. Radial Styloid": "stylion_right",
    "Lt. Radial Styloid": "stylion_left",
    "Rt. Ulnar Styloid": "ulnar_stylion_right",
    "Lt. Ulnar Styloid": "ulnar_stylion_left",
    "Rt. Metacarpal-Phal. II": "metacarpale_ii_right",
    "Lt. Metacarpal-Phal. II": "metacarpale_ii_left",
    "Rt. Metacarpal-Phal. V": "metacarpale_v_right",
    "Lt. Metacarpal-Phal. V": "metacarpale_v_left",
    "Rt. Dactylion": "dactylion_right",
    "Lt. Dactylion": "dactylion_left",
    "Rt. Femoral Lateral Epicn": "lateral_femoral_epicondyle_right",
    "Lt. Femoral Lateral Epicn": "lateral_femoral_epicondyle_left",
    "Rt. Lateral Malleolus": "lateral_malleolus_right",
    "Lt. Lateral Malleolus": "lateral_malleolus_left",
    "Rt. Metatarsal-Phal. I": "metatarsale_tibiale_right",
    "Lt. Metatarsal-Phal. I": "metatarsale_tibiale_left",
    "Rt. Metatarsal-Phal. V": "metatarsale_fibulare_right",
    "Lt. Metatarsal-Phal. V": "metatarsale_fibulare_left",
    "Rt. Calcaneous, Post.": "pternion_right",
    "Lt. Calcaneous, Post.": "pternion_left",
}


def normalize(name: str) -> str:
    """A landmark name as matched: lower case, punctuation to spaces, one space between words
    ("Rt. Metacarpal Phal. II" and "RT METACARPAL-PHAL II" are one name)."""
    return " ".join(re.sub(r"[.,/\-_]", " ", name.lower()).split())


_TO_TEMPLATE = {normalize(k): v for k, v in CAESAR_TO_TEMPLATE.items()}


def _number(token: str) -> float | None:
    try:
        x = float(token)
    except ValueError:
        return None
    return x


def read_lnd(path: str | Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """Read a CAESAR-style ``.lnd`` landmark file; the landmarks the template has, by its names.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    markers : dict of str to (3,) float64
        Template landmark name -> position (the file's frame and units).
    notes : list of str
        What was left out: landmarks the measurers did not find (0, 0, 0)
        and those the template has no counterpart for.

    Raises
    ------
    BodyShapeError
        Missing or oversized file, a landmark line without a name or a
        position, a non-finite coordinate, a landmark given twice, or no
        landmark at all.
    """
    path = Path(path)
    text = read_text(path, LND_LIMIT, "landmark file")
    lines = text.splitlines()
    # The landmarks are between "AUX =" and "END ="; a file without the
    # header markers is landmarks throughout.
    heads = [i for i, ln in enumerate(lines) if ln.strip().upper().startswith("AUX")]
    start = heads[0] + 1 if heads else 0
    markers: dict[str, np.ndarray] = {}
    seen_names: dict[str, int] = {}
    not_found, no_counterpart = [], []
    columns = None
    for i in range(start, len(lines)):
        line = lines[i].strip()
        if not line or line.startswith("#"):
            continue
        if line.upper().startswith("END"):
            break
        if "=" in line and not heads:
            continue                          # a header line, no AUX section
        tokens = line.split()
        numbers = []
        for t in tokens:
            x = _number(t)
            if x is None:
                break
            numbers.append(x)
        name = " ".join(tokens[len(numbers):])
        where = f"{path}, line {i + 1}"
        if len(numbers) < 4 or not name:
            raise BodyShapeError(f"{where}: expected an index, x, y, z and a landmark name, "
                                 f"got {short_repr(line, 60)}")
        # Every landmark line has the file's columns: one short of a number
        # would read its index or a flag as a coordinate.
        columns = columns or (len(numbers), i + 1)
        if len(numbers) != columns[0]:
            raise BodyShapeError(f"{where}: {len(numbers)} numbers before the name, where the "
                                 f"landmark on line {columns[1]} has {columns[0]}")
        xyz = np.array(numbers[-3:], float)
        if not all(math.isfinite(v) for v in xyz):
            raise BodyShapeError(f"{where}: the position of {name!r} is not finite")
        key = normalize(name)
        if key in seen_names:
            raise BodyShapeError(f"{where}: landmark {name!r} is listed twice (first on line "
                                 f"{seen_names[key]})")
        seen_names[key] = i + 1
        if not xyz.any():
            not_found.append(name)
            continue
        ours = _TO_TEMPLATE.get(key)
        if ours is None:
            no_counterpart.append(name)
            continue
        markers[ours] = xyz
    if not seen_names:
        raise BodyShapeError(f"{path}: no landmarks (a CAESAR-style .lnd file lists them "
                             "after 'AUX =', one a line: index, x, y, z, name)")
    notes = []
    if not_found:
        notes.append(f"{path.name}: {len(not_found)} landmark(s) not found by the measurers "
                     f"(at 0, 0, 0), left out: {some_names(not_found, 6)}")
    if no_counterpart:
        notes.append(f"{path.name}: {len(no_counterpart)} landmark(s) the template has no "
                     f"counterpart for, not used: {some_names(no_counterpart, 6)}")
    return markers, notes
