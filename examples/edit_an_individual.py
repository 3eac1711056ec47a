"""Edit an individual: eight kilograms more, stature held, its own detail kept.

    python examples/edit_an_individual.py [OUT_DIR]

An individual is any mesh in the template's topology: a fitted scan
(``bodyshape-build fit``) or a body exported by BodyShape, at either
resolution, in any of the formats it writes.
"""

import sys
from pathlib import Path

import bodyshape_app as bs

def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_output")
    out.mkdir(parents=True, exist_ok=True)

    model = bs.load_model("male")
    # Stand-in for a scan: a short, light man written to disk as a PLY.
    person = bs.synthesize(model, stature=1.66, weight=62, exact=True)
    person.export(out / "person.ply")

    before = bs.measure(out / "person.ply")
    edited = bs.edit(model, out / "person.ply", {"weight": before["weight"] + 8},
                     hold=["stature", "shoulder_breadth"], exact=True)
    edited.export(out / "person_plus_8kg.ply")
    after = bs.measure(out / "person_plus_8kg.ply")

    for name in ("stature", "shoulder_breadth", "weight", "waist_circumference"):
        print(f"{name:22s} {before[name]:8.3f} -> {after[name]:8.3f}")


if __name__ == "__main__":
    main()
