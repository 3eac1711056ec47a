"""Build a small shape model from a generated corpus, then use it.

    python examples/build_a_model.py [OUT_DIR] [N_PER_SEX]

The bundled models come from 500 + 500 measurement twins
(``bodyshape-build default-models``); this example makes a few, to show the
builder's Python face: corpus -> model file -> the runtime library.
The corpus generator runs worker processes (spawned), so the script's work
sits under ``if __name__ == "__main__"``.
"""

import sys
from pathlib import Path

import bodyshape_app as bs
import model_builder as mb
from bodyshape_app.core.vocabulary import ESSENTIAL_NAMES


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_output")
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 6

    # Bodies that reproduce real ANSUR II people's measurements (the shipped
    # twins); the twelve essentials only, a quick draft (all 58: four times longer).
    mb.generate_corpus(out / "corpus", n_male=n, n_female=n, seed=1, jobs=1, force=True,
                       measurements=ESSENTIAL_NAMES)
    corpus = mb.load_corpus(out / "corpus")
    built = mb.build_model(corpus, sex="all", n_components=2 * n - 2,
                           attributes=["stature", "weight", "sex"])
    path = mb.write_model(out / "small.npz", built)

    model = bs.load_model(path)
    print(f"{model.name}: {model.n_components} components from {len(model.train_weights)} bodies; "
          f"attributes {', '.join(model.attribute_names)}")
    body = bs.synthesize(model, stature=1.75, weight=72, sex=1)
    print(f"stature {body.measurements['stature']:.3f} m, weight {body.measurements['weight']:.1f} kg")


if __name__ == "__main__":
    main()
