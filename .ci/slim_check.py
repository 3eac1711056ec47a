"""The runtime library without its extras: run by .ci/run in a venv made by `pip install .`.

Proves what the README promises of `pip install bodyshape`: `import
bodyshape_app`, synthesis, measurement, export and the headless commands
work without PySide6, pyvista, matplotlib and dask, and what needs them
says in one line which extra brings it.
"""

import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

HEAVY = ("PySide6", "pyvista", "pyvistaqt", "matplotlib", "dask", "vtk")


def bodyshape(*args, expect=0):
    proc = subprocess.run([sys.executable, "-m", "bodyshape_app.cli", *args],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == expect, (args, proc.returncode, proc.stdout[-2000:],
                                       proc.stderr[-2000:])
    return proc


def main() -> None:
    present = [m for m in HEAVY if importlib.util.find_spec(m) is not None]
    assert not present, f"the slim install brought {present}"
    import bodyshape_app as bs

    assert "site-packages" in bs.__file__, bs.__file__   # the wheel, not a checkout
    model = bs.load_model("female")
    body = bs.synthesize(model, stature=1.65, weight=60, exact=True)
    assert abs(body.measurements["stature"] - 1.65) < 1e-3
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        body.export(tmp / "a.glb", rig="default", pose="t-pose")
        body.export(tmp / "a.ply", resolution="fine")
        edited = bs.edit(model, str(tmp / "a.ply"), {"weight": 66}, hold=["stature"], exact=True)
        assert abs(bs.measure(edited)["weight"] - 66) < 0.1
        bodyshape("info", "male")
        bodyshape("synth", "--model", "male", "--set", "stature=180cm", "-o", str(tmp / "b.obj"))
        out = bodyshape("measure", str(tmp / "b.obj"), "--json").stdout
        assert '"stature": 1.8' in out, out[:300]
        bodyshape("predict", "--model", "male", "--set", "stature=1.8")
        for args, extra in ((["render", "--model", "male", "--set", "stature=1.8", "-o", str(tmp / "x.png")],
                             "render"),
                            (["gui"], "window")):
            err = bodyshape(*args, expect=2).stderr.strip()
            assert len(err.splitlines()) == 1 and f"bodyshape[{extra}]" in err, err
    print("slim install: synthesis, measurement, export and the headless commands work "
          f"without {', '.join(HEAVY)}")


if __name__ == "__main__":
    main()
