"""Make a body from a few measurements, print what it measures, export it.

    python examples/synthesize_and_export.py [OUT_DIR]
"""

import sys
from pathlib import Path

import bodyshape_app as bs
from bodyshape_app.core.units import fmt

def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_output")
    out.mkdir(parents=True, exist_ok=True)

    model = bs.load_model("female")
    # Lengths in centimetres here; the library's own unit is the metre.
    body = bs.synthesize(model, stature=170, hip_circumference=100, weight=65,
                         units="cm", exact=True)
    for name, value in body.measurements.items():
        print(f"{name:22s} {fmt(value, model.attribute(name).unit)}")
    if body.message:
        print("note:", body.message)

    body.export(out / "body.obj")                       # 13,380 vertices, the template's order
    body.export(out / "body_fine.glb", resolution="fine")  # 53,514 vertices
    mesh = body.to_trimesh()                            # a trimesh.Trimesh for your own work
    print(f"volume {mesh.volume * 1000:.1f} litres; wrote {out / 'body.obj'} and "
          f"{out / 'body_fine.glb'}")


if __name__ == "__main__":
    main()
