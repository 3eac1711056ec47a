"""MakeHuman's naming rules: macro variables, name tokens and their weights.

A *macro* target's file name is a dash-separated list of tokens, one per macro
variable (``female-young-maxmuscle-averageweight-maxheight``); MakeHuman
weights it by the product of each token's interpolation weight for the
current modifier values.  *Local* targets come in ``decr``/``incr`` (or
``in``/``out``, ``up``/``down`` ...) pairs driven by one signed modifier.
The importer reads target names with these rules, the blender weights them.
"""

from __future__ import annotations

#: Macro variables, their tokens and the breakpoints of their interpolation.
#: A token's weight is the piecewise-linear "hat" that is 1 at its own
#: breakpoint and 0 at the neighbouring ones; an empty token ("") stands for
#: the neutral value and has no target of its own.
MACRO_VARIABLES: dict[str, tuple[tuple[str, float], ...]] = {
    "gender": (("female", 0.0), ("male", 1.0)),
    # Children and babies are not in our population: ages below 25 clamp to
    # "young" (0.5), so the baby/child targets are not imported.
    "age": (("young", 0.5), ("old", 1.0)),
    "muscle": (("minmuscle", 0.0), ("averagemuscle", 0.5), ("maxmuscle", 1.0)),
    "weight": (("minweight", 0.0), ("averageweight", 0.5), ("maxweight", 1.0)),
    "height": (("minheight", 0.0), ("", 0.5), ("maxheight", 1.0)),
    "proportions": (("uncommonproportions", 0.0), ("", 0.5), ("idealproportions", 1.0)),
    "cupsize": (("mincup", 0.0), ("averagecup", 0.5), ("maxcup", 1.0)),
    "firmness": (("minfirmness", 0.0), ("averagefirmness", 0.5), ("maxfirmness", 1.0)),
}
#: The three ethnic blends; their weights are normalised to sum to one.
RACES = ("african", "asian", "caucasian")

#: The variable each token belongs to ("race" for the ethnic blends), so a
#: name token is looked up once, not searched for in every variable.
TOKEN_VARIABLE = {tok: var for var, toks in MACRO_VARIABLES.items() for tok, _ in toks if tok}
TOKEN_VARIABLE.update({r: "race" for r in RACES})

#: MakeHuman's default modifier values (an average young adult, halfway
#: between female and male).
MACRO_DEFAULTS = {
    "gender": 0.5, "age": 0.5, "muscle": 0.5, "weight": 0.5, "height": 0.5,
    "proportions": 0.5, "cupsize": 0.5, "firmness": 0.5,
    "african": 1 / 3, "asian": 1 / 3, "caucasian": 1 / 3,
}

#: Opposite suffixes that make a local target pair; the first is the
#: negative side of the modifier.
PAIR_SUFFIXES = (("decr", "incr"), ("in", "out"), ("down", "up"),
                 ("backward", "forward"))


def token_weight(token: str, values: dict[str, float]) -> tuple[float, str, float]:
    """Weight of one name token for the given modifier values.

    Returns
    -------
    weight : float
    variable : str
        The macro variable the token belongs to.
    slope : float
        d weight / d variable (for race, with respect to that race's own
        unnormalised value, ignoring the normalisation).
    """
    var = TOKEN_VARIABLE[token]
    if var == "race":
        total = sum(values[r] for r in RACES)
        return values[token] / total, token, 1.0 / total
    pts = MACRO_VARIABLES[var]
    # Clamp below the variable's imported span (age starts at "young"); above
    # it the last segment extrapolates linearly, which the corpus uses to
    # reach heavier bodies than MakeHuman's "maxweight" (a BMI of about 22
    # for its young woman, where ANSUR II women average 25.5).
    x = max(float(values[var]), pts[0][1])
    # The segment holding x (a breakpoint belongs to the segment above it,
    # the top one to the last), so the slope is one-sided at a kink.
    k = max(i for i in range(len(pts) - 1) if pts[i][1] <= x or i == 0)
    (tok_lo, lo), (tok_hi, hi) = pts[k], pts[k + 1]
    f = (x - lo) / (hi - lo)
    if token == tok_lo:
        return 1.0 - f, var, -1.0 / (hi - lo)
    if token == tok_hi:
        return f, var, 1.0 / (hi - lo)
    if any(tok == token for tok, _ in pts):
        return 0.0, var, 0.0
    raise KeyError(token)


def macro_weight(tokens: tuple[str, ...], values: dict[str, float]) -> float:
    """MakeHuman's weight of a macro target: the product of its tokens' weights."""
    w = 1.0
    for t in tokens:
        w *= token_weight(t, values)[0]
    return w


def macro_tokens(stem: str) -> tuple[str, ...] | None:
    """Tokens of a macro target name, or None for a target we do not import."""
    toks = tuple(t for t in stem.split("-") if t != "universal")
    if any(t in ("baby", "child") for t in toks):
        return None
    if not all(t in TOKEN_VARIABLE for t in toks):
        return None
    return toks


def local_pair(stem: str) -> tuple[str, int] | None:
    """(modifier name, side) of a local target: side -1 or +1."""
    for neg, pos in PAIR_SUFFIXES:
        for suffix, side in ((neg, -1), (pos, +1)):
            if stem.endswith("-" + suffix):
                return stem[: -len(suffix) - 1] + f"-{neg}|{pos}", side
    return None
