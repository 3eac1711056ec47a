"""Hostile input, round two, items 9, 11, 14 and 15's bone names: pose files,
the Python API, and the synthesis arguments (demographic ranges, batch warnings).

Each hostile file is built in the test; each case asserts the fixed
behaviour: one :class:`BodyShapeError` line (exit 2 from the command line),
nothing written.  The hypothesis targets (pose files, the public API's
arguments) run ``BODYSHAPE_FUZZ_EXAMPLES`` inputs each (default 25), as in
``test_fuzz_loaders.py``; set it higher for a campaign.
"""

import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import bodyshape_app as bs
from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.population.statistics import load_population
from bodyshape_app.rig.poses import Pose, pose_body, read_pose
from bodyshape_app.rig.skeleton import RIG_NAMES, load_rig
from bodyshape_app.rig.skinning import quaternion_matrix
from bodyshape_app.app.state import AppState
from bodyshape_app.mesh.template import load_template
from bodyshape_app.core.units import LENGTH_UNITS, check_demographic, demographic_range
from hostile import assert_clean_exit, run_main

EXAMPLES = int(os.environ.get("BODYSHAPE_FUZZ_EXAMPLES", "25"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])


def _mostly(valid, junk):
    """``valid`` four times in five, else ``junk``: most inputs then get past
    the first check, to the body and the checks after it."""
    # (one_of would flatten junk's own branches in beside valid's and drown it.)
    return st.sampled_from((0, 0, 0, 0, 1)).flatmap(lambda k: (valid, junk)[k])


@pytest.fixture(scope="module")
def male():
    return bs.load_model("male")


@pytest.fixture(scope="module")
def combined():
    return bs.load_model("all")


@pytest.fixture(scope="module")
def body(male):
    return bs.synthesize(male, stature=1.78, weight=78)


def _one_line_error(proc, *absent):
    """Exit 2, one error line, and none of ``absent`` written."""
    assert_clean_exit(proc, ok=(2,))
    for path in absent:
        assert not os.path.lexists(path), path
    return proc.stderr


def _refused(call, *words):
    with pytest.raises(BodyShapeError) as info:
        call()
    text = str(info.value)
    assert "\n" not in text and len(text) < 500, text[:600]
    for w in words:
        assert w in text, (w, text)
    return text


# --- 9. pose files ------------------------------------------------------------

MPFB_BAD = {
    "skeleton list": {"skeleton_type": ["default"], "bone_rotations": {}},
    "skeleton object": {"skeleton_type": {"name": "default"}, "bone_rotations": {}},
    "modes list": {"skeleton_type": "default", "bone_rotations": {},
                   "bone_rotation_modes": ["XYZ"]},
    "mode list": {"skeleton_type": "default", "bone_rotations": {},
                  "bone_rotation_modes": {"upperarm01.L": ["XYZ"]}},
    "mode object": {"skeleton_type": "default", "bone_rotations": {},
                    "bone_rotation_modes": {"upperarm01.L": {"mode": "XYZ"}}},
    "rotations list": {"skeleton_type": "default", "bone_rotations": [[0, 0, 0]]},
    "translations list": {"skeleton_type": "default", "bone_rotations": {},
                          "bone_translations": [1, 2]},
    "ik not bool": {"skeleton_type": "default", "bone_rotations": {}, "has_ik_bones": "no"},
    "mode mismatch": {"skeleton_type": "default",
                      "bone_rotations": {"upperarm01.L": [1, 0, 0, 0]},
                      "bone_rotation_modes": {"upperarm01.L": "XYZ"}},
}
OURS_BAD = {
    "rig list": {"rig": ["mixamo"], "units": "degrees", "rotations": {}},
    "rig object": {"rig": {"mixamo": 1}, "units": "degrees", "rotations": {}},
    "units list": {"rig": "mixamo", "units": ["degrees"], "rotations": {}},
    "units object": {"rig": "mixamo", "units": {}, "rotations": {}},
    "description number": {"rig": "mixamo", "units": "degrees", "rotations": {},
                           "description": 5},
    "zero quaternion": {"rig": "game_engine", "units": "degrees",
                        "rotations": {"upperarm_l": {"quaternion": [0, 0, 0, 0]}}},
}


@pytest.mark.parametrize("label", [*MPFB_BAD, *OURS_BAD])
def test_pose_field_of_the_wrong_type_is_one_line(tmp_path, label):
    path = tmp_path / "pose.json"
    path.write_text(json.dumps({**MPFB_BAD, **OURS_BAD}[label]))
    _refused(lambda: read_pose(path), str(path))


@pytest.mark.parametrize("command", ["synth", "batch", "edit", "render", "export"])
def test_mpfb_list_skeleton_type_refused_by_every_command(tmp_path, body, command):
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(MPFB_BAD["skeleton list"]))
    individual = tmp_path / "me.ply"
    body.export(individual)
    out = tmp_path / "out.glb"
    args = {
        "synth": ["synth", "--model", "male", "--set", "stature=1.7", "--rig", "default"],
        "batch": ["synth", "--model", "male", "--batch", str(tmp_path / "b.csv")],
        "edit": ["edit", str(individual), "--model", "male", "--set", "weight=70"],
        "render": ["render", "--model", "male", "--set", "stature=1.7"],
    }
    (tmp_path / "b.csv").write_text("id,stature\na,1.7\n")
    if command == "export":
        _refused(lambda: body.export(out, rig="default", pose=str(pose)), "skeleton_type")
    else:
        if command == "render":
            out = tmp_path / "out.png"
        elif command == "batch":
            out = tmp_path / "crowd"
        err = _one_line_error(run_main(main, *args[command], "--pose", str(pose), "-o", str(out)),
                              out)
        assert "'skeleton_type' must be a string, not a list" in err
    assert not out.exists()


def test_quaternion_too_large_for_its_norm_is_the_rotation_it_names(tmp_path):
    path = tmp_path / "q.json"
    rotation = lambda q: read_pose(_pose_file(path, {"upperarm_l": {"quaternion": q}})) \
        .rotations["upperarm_l"]
    huge = rotation([0, 1e200, 1e200, 0])
    # Before: the norm overflowed to inf and the rotation was the identity.
    np.testing.assert_allclose(huge, quaternion_matrix(np.array([0, 1, 1, 0.0])), atol=1e-12)
    assert not np.allclose(huge, np.eye(3))
    np.testing.assert_allclose(rotation([1e-300, 0, 0, 0]), np.eye(3))
    np.testing.assert_allclose(rotation([0, 0, 5e-324, 0]), quaternion_matrix([0, 0, 1.0, 0]))
    # MPFB2's bare four-number bones go the same way.
    mpfb = tmp_path / "m.json"
    mpfb.write_text(json.dumps({"skeleton_type": "default",
                                "bone_rotations": {"upperarm01.L": [0, 1e200, 1e200, 0]},
                                "bone_rotation_modes": {"upperarm01.L": "QUATERNION"}}))
    np.testing.assert_allclose(read_pose(mpfb).rotations["upperarm01.L"], huge)


def _pose_file(path, rotations, rig="game_engine"):
    path.write_text(json.dumps({"rig": rig, "units": "degrees", "rotations": rotations}))
    return path


def test_unknown_bone_of_half_a_megabyte_is_echoed_short(tmp_path):
    name = "b" * 500_000
    path = _pose_file(tmp_path / "big.json", {name: [0, 0, 0]})
    text = _refused(lambda: read_pose(path), "has no bone")
    assert "bbbb..." in text and len(text) < len(str(path)) + 200
    out = tmp_path / "x.glb"
    err = _one_line_error(run_main(main, "synth", "--model", "male", "--set", "stature=1.7",
                                   "--pose", str(path), "-o", str(out)), out)
    assert len(err) < 1000
    # A Pose made in code reaches the rig's own lookup: cut short there too.
    pose = Pose("p", "game_engine", {name: np.eye(3)})
    text = _refused(lambda: pose_body(load_template().vertices, pose, load_rig("game_engine")))
    assert len(text) < 200


# A pose file's JSON: schema keys with values of every JSON type.
_leaf = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                  st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=6))
_json = st.recursive(_leaf, lambda kids: st.lists(kids, max_size=3)
                     | st.dictionaries(st.text(max_size=6), kids, max_size=3), max_leaves=8)
_num = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-10**20, 10**20),
                 st.sampled_from([0, 1e200, -1e200, 5e-324, 1e308, -1e308]))
_angle = _mostly(st.floats(-180, 180), _num)
_rotation = _mostly(
    st.one_of(st.lists(_angle, min_size=3, max_size=3), st.lists(_num, min_size=4, max_size=4),
              st.fixed_dictionaries({"quaternion": st.lists(_num, min_size=4, max_size=4)})),
    _json)


def _bones(rig):
    names = list(load_rig(rig).bone_names)
    return _mostly(st.sampled_from(names), st.sampled_from(["nope", "", "x" * 1000]))


def _field(valid):
    return _mostly(valid, _json)


_ours = st.fixed_dictionaries(
    {"rig": _field(st.just("game_engine")), "units": _field(st.sampled_from(["degrees",
                                                                              "radians"])),
     "rotations": _field(st.dictionaries(_bones("game_engine"), _rotation, min_size=1,
                                         max_size=4))},
    optional={"description": _field(st.text(max_size=20))})
_mpfb = st.fixed_dictionaries(
    {"skeleton_type": _field(st.sampled_from(["default", "default_no_toes"])),
     "bone_rotations": _field(st.dictionaries(_bones("default"), _rotation, min_size=1,
                                         max_size=4))},
    optional={"bone_rotation_modes": _field(st.dictionaries(
        _bones("default"), _field(st.sampled_from(["XYZ", "QUATERNION", "ZYX"])), max_size=4)),
        "bone_translations": _field(st.just({})), "has_ik_bones": _field(st.booleans())})
# Now and then a key no pose file has, or another rig's name.
_odd = st.one_of(_ours.map(lambda d: {**d, "rotatoins": {}}),
                 _ours.map(lambda d: {**d, "rig": "mixamo"}), _json)


@FUZZ
@given(doc=_mostly(st.one_of(_ours, _mpfb), _odd))
def test_fuzz_pose_files(tmp_path, doc):
    path = tmp_path / "fuzz.json"
    path.write_text(json.dumps(doc))
    try:
        pose = read_pose(path)
    except BodyShapeError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 1000, str(exc)[:1000]
        event("refused")
        return
    event(f"read, {('no bone', 'one bone', 'bones')[min(len(pose.rotations), 2)]}")
    for r in pose.rotations.values():       # every rotation a rotation
        assert np.isfinite(r).all()
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
    assert np.isfinite(pose_body(load_template().vertices, pose).vertices).all()


# --- 11. the Python API ----------------------------------------------------------

def test_api_refuses_bad_arguments_in_one_line(male, body):
    cases = [
        (lambda: bs.synthesize(male, stature=1.8, others="median"), ["others", "'trend'"]),
        (lambda: bs.edit(male, body, {"weight": 70}, hold="stature"), ["hold"]),
        (lambda: bs.edit(male, body, None), ["changes"]),
        (lambda: bs.synthesize(None, stature=1.8), ["ShapeModel"]),
        (lambda: bs.edit(None, body, {"weight": 70}), ["ShapeModel"]),
        (lambda: bs.measure(5), ["mesh path"]),
        (lambda: bs.edit(male, 5, {"weight": 70}), ["mesh path"]),
        (lambda: bs.load_model(5), ["string or a path"]),
        (lambda: bs.load_model(10 ** 5000), ["too long to show"]),
        (lambda: body.export(5), ["path"]),
        (lambda: bs.synthesize(male, stature=True), ["stature", "number", "True"]),
        (lambda: bs.synthesize(male, {"weight": False}), ["weight", "number"]),
        (lambda: bs.synthesize(male, stature="1.8"), ["number"]),
        (lambda: bs.synthesize(male, stature=10 ** 400), ["finite"]),
        (lambda: bs.synthesize(male, stature=10 ** 5000), ["finite"]),
        (lambda: bs.synthesize(male, [("stature", 1.8)]), ["dict"]),
        (lambda: bs.synthesize(male, {5: 1.8}), ["unknown attribute"]),
        (lambda: bs.synthesize(male, {"x" * 100_000: 1.8}), ["unknown attribute"]),
        (lambda: bs.synthesize(male, stature=1.8, units="km"), ["units", "'cm'"]),
        (lambda: bs.synthesize(male, units="km"), ["units"]),
        (lambda: bs.synthesize(male, stature=1.8, exact="yes"), ["exact", "True or False"]),
        (lambda: bs.edit(male, body, {"weight": 70}, hold=["nope"]), ["unknown attribute"]),
        (lambda: bs.edit(male, body, {"weight": 70}, hold=[None]), ["unknown attribute"]),
        (lambda: bs.measure(np.full((5, 3), "a", dtype=object)), ["numbers"]),
        (lambda: bs.synthesize(male, age=-5), ["age", "18-56"]),
    ]
    for call, words in cases:
        _refused(call, *words)


def test_api_hold_none_is_nothing_held_and_numbers_of_numpy_are_numbers(male, body):
    edited = bs.edit(male, body, {"weight": 70.0}, hold=None)
    assert edited.achieved["weight"] == pytest.approx(70.0, abs=3)
    made = bs.synthesize(male, stature=np.float32(1.8), weight=np.int64(80))
    assert made.achieved["stature"] == pytest.approx(1.8, abs=0.02)


# Integers beyond float range, and beyond what repr() shows (4300 digits).
_HUGE = st.sampled_from([10 ** 400, -10 ** 400, 10 ** 5000])
_junk = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), _HUGE,
                  st.floats(), st.text(max_size=8), st.lists(st.integers(), max_size=2),
                  st.just(object()))
_value = st.one_of(st.sampled_from([1.8, 1.6, 75.0, 0.4, 30.0, 180.0, -5.0, 0.0, 60.0, 0.5]),
                   st.floats(), st.integers(-300, 300), st.booleans(),
                   st.builds(np.float32, st.floats(0.25, 3, width=32)), _junk)
_names = st.sampled_from(["stature", "weight", "age", "neck_circumference", "sex", "Stature"])


# Plausible requests of the male model, or any mapping of anything.
_plausible = st.fixed_dictionaries({}, optional={
    "stature": st.floats(1.5, 2.0), "weight": st.floats(55, 110), "age": st.floats(18, 56),
    "neck_circumference": st.floats(0.33, 0.45)})
_values = _mostly(_plausible, st.one_of(
    st.none(), _junk, st.dictionaries(st.one_of(_names, st.text(max_size=6), st.integers()),
                                      _value, max_size=3)))
_flag = _mostly(st.booleans(), st.one_of(st.just(np.bool_(True)), _junk))


def _survives(call):
    """``call()`` returns, or raises one line of BodyShapeError; never anything else.

    Which happened is a hypothesis event (``--hypothesis-show-statistics``
    shows how many inputs got through to a body).
    """
    try:
        result = call()
    except BodyShapeError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 2000, str(exc)[:2000]
        event("refused: " + str(exc)[:25])
        return None
    event("made")
    return result


@FUZZ
@given(model=_mostly(st.just("male"), _junk), values=_values,
       kwargs=_mostly(st.just({}), st.dictionaries(_names, _value, max_size=3)), exact=_flag,
       others=_mostly(st.sampled_from(["trend", "mean"]), st.one_of(st.just("median"), _junk)),
       units=_mostly(st.just("m"), st.one_of(st.sampled_from([*LENGTH_UNITS, "km"]), _junk)))
def test_fuzz_api_synthesize(male, model, values, kwargs, exact, others, units):
    model = male if model == "male" else model
    made = _survives(lambda: bs.synthesize(model, values, exact=exact, others=others,
                                           units=units, **kwargs))
    if made is not None:
        assert np.isfinite(made.vertices).all()


_bodies = _mostly(st.sampled_from(["body", "array", "trimesh"]),
                  st.sampled_from(["nan", "short", "flat", "ints", "objects", "missing", "int",
                                   "none"]))


def _as_body(kind, body, tmp):
    v = np.asarray(body.vertices)
    return {"body": body, "array": v, "trimesh": body.to_trimesh(),
            "nan": np.where(np.arange(len(v))[:, None] == 7, np.nan, v),
            "short": v[:10], "flat": v[:, :2], "ints": (v * 1000).astype(int),
            "objects": v.astype(object), "missing": str(tmp / "none.ply"), "int": 3,
            "none": None}[kind]


@pytest.mark.slow
@FUZZ
@given(kind=_bodies, changes=_values, exact=_flag,
       hold=_mostly(st.one_of(st.none(), st.sampled_from([(), ["stature"], ("weight",),
                                                          {"neck_circumference"}])),
                    st.one_of(st.lists(st.one_of(_names, _junk), max_size=2),
                              st.just("stature"), _junk)),
       units=_mostly(st.just("m"), st.one_of(st.sampled_from([*LENGTH_UNITS]), _junk)))
def test_fuzz_api_edit_and_measure(male, body, tmp_path, kind, changes, exact, hold, units):
    individual = _as_body(kind, body, tmp_path)
    _survives(lambda: bs.measure(individual))
    edited = _survives(lambda: bs.edit(male, individual, changes, hold=hold, exact=exact,
                                       units=units))
    if edited is not None:
        assert np.isfinite(edited.vertices).all()


@FUZZ
@given(name=_mostly(st.sampled_from(["b.ply", "b.obj", "b.stl", "b.glb"]),
                   st.one_of(st.sampled_from(["b.txt", "b"]), _junk)),
       resolution=_mostly(st.sampled_from(["base", "fine"]), st.one_of(st.just("ultra"), _junk)),
       fmt=_mostly(st.none(), st.one_of(st.sampled_from(["ply", "glb", "xyz"]), _junk)),
       rig=_mostly(st.sampled_from([None, *RIG_NAMES, "none"]),
                   st.one_of(st.just("kinect"), _junk)),
       pose=_mostly(st.sampled_from([None, "a-pose", "t-pose", "seated", "x.json"]),
                    st.one_of(st.just("sitting"), _junk)))
@pytest.mark.slow
def test_fuzz_body_export(body, tmp_path, name, resolution, fmt, rig, pose):
    path = tmp_path / name if isinstance(name, str) else name
    if isinstance(pose, str) and pose.endswith(".json"):
        pose = str(_pose_file(tmp_path / pose, {"upperarm_l": [0, 0, 30]}))
    _survives(lambda: body.export(path, resolution=resolution, fmt=fmt, rig=rig, pose=pose))
    _survives(lambda: body.to_trimesh(resolution))


# --- 14. demographic ranges, batch warnings ---------------------------------------

def test_demographic_range_is_the_models_people(male, combined):
    assert demographic_range(male.attribute("age")) == (18.0, 56.0)
    assert demographic_range(combined.attribute("sex")) == (0.0, 1.0)
    assert demographic_range(male.attribute("stature")) is None
    assert check_demographic(male.attribute("age"), 18.0) == 18.0
    for bad in (-5, 3.4, 17.9, 56.5, 120):
        _refused(lambda: check_demographic(male.attribute("age"), bad), "18-56 y")
    for bad in (5, -0.01, 1.0001):
        _refused(lambda: check_demographic(combined.attribute("sex"), bad), "0 (female)")


@pytest.mark.parametrize("args", [
    ["synth", "--model", "male", "--set", "age=-5"],
    ["synth", "--model", "male", "--set", "age=3.4"],
    ["synth", "--model", "all", "--set", "sex=5"],
    ["edit", "{individual}", "--model", "male", "--set", "age=-40"],
    ["edit", "{individual}", "--model", "all", "--set", "sex=5"],
    ["synth", "--model", "male", "--batch", "{csv}"],
])
def test_demographic_out_of_range_refused_everywhere(tmp_path, body, args):
    individual = tmp_path / "me.ply"
    body.export(individual)
    csv = tmp_path / "req.csv"
    csv.write_text("id,stature,age\nok,1.75,30\nyoung,1.75,-5\n")
    out = tmp_path / ("crowd" if "--batch" in args else "out.ply")
    args = [a.format(individual=individual, csv=csv) for a in args]
    err = _one_line_error(run_main(main, *args, "-o", str(out)), out)
    assert "outside" in err and ("18-56 y" in err or "0 (female) to 1 (male)" in err)
    if "--batch" in args:
        assert "line 3" in err


def test_demographic_in_range_still_made(tmp_path):
    out = tmp_path / "b.ply"
    proc = run_main(main, "synth", "--model", "all", "--set", "sex=1", "--set", "age=56",
                    "-o", str(out))
    assert proc.returncode == 0 and out.exists(), proc.stderr


def test_window_refuses_an_age_outside_the_range(male):
    state = AppState(male, exact=False)
    w = state.weights.copy()
    _refused(lambda: state.set_value("age", -50.0), "18-56 y")
    np.testing.assert_array_equal(state.weights, w)
    state.set_value("age", 40.0)
    assert state.requested["age"] == 40.0


def test_batch_warns_per_row_of_an_atypical_body(tmp_path, male):
    # Every attribute at the survey's male mean: the regression's body has a
    # 55.5 cm neck for 39.8 cm asked. Single synth warns; so must each row.
    population = load_population()
    mean = dict(zip(population.variables, population.mean("male")))
    values = {n: mean[n] for n in male.attribute_names if n in mean}
    assert len(values) >= 50
    csv = tmp_path / "req.csv"
    csv.write_text("id," + ",".join(values) + "\n"
                   + "everything," + ",".join(f"{x:.6g}" for x in values.values()) + "\n"
                   + "plain," + ",".join("" if n != "stature" else "1.75" for n in values)
                   + "\n")
    out = tmp_path / "crowd"
    proc = run_main(main, "synth", "--model", "male", "--batch", str(csv), "-o", str(out),
                    "--no-exact")
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "less typical than" in ln]
    assert len(warned) == 1 and "warning: everything: " in warned[0], proc.stderr
    single = run_main(main, "synth", "--model", "male", "--no-exact",
                      *[f"--set={k}={x:.6g}" for k, x in values.items()],
                      "-o", str(tmp_path / "one.ply"))
    assert "less typical than" in single.stderr


# --- 15. names echoed cut short --------------------------------------------------

def test_huge_names_from_the_command_line_and_csv_are_echoed_short(tmp_path, body):
    name = "n" * 100_000
    out = tmp_path / "o.ply"
    for args in (["--set", f"{name}=1"], ["--set", f"stature={name}"],
                 ["--set", "stature=1.7", "--set", "weight=70", "--set", name]):
        err = _one_line_error(run_main(main, "synth", "--model", "male", *args, "-o", str(out)),
                              out)
        assert len(err) < 1500, len(err)
    csv = tmp_path / "req.csv"
    csv.write_text("id," + ",".join(f"{c * 50_000}" for c in "abcdefg") + "\nr,1,2,3,4,5,6,7\n")
    crowd = tmp_path / "crowd"
    err = _one_line_error(run_main(main, "synth", "--model", "male", "--batch", str(csv),
                                   "-o", str(crowd)), crowd)
    assert "unknown column" in err and "and 2 more" in err and len(err) < 1500, len(err)
    individual = body.export(tmp_path / "me.ply")
    err = _one_line_error(run_main(main, "edit", str(individual), "--model", "male", "--hold",
                                   name, "--set", "weight=70", "-o", str(out)), out)
    assert "unknown attribute 'nnnn" in err and len(err) < 1500


def test_a_session_asking_an_age_beyond_the_models_people_is_refused(male, tmp_path):
    state = AppState(male)
    state.set_value("stature", 1.82, undoable=True)
    path = tmp_path / "s.json"
    state.save_session(path)
    doc = json.loads(path.read_text())
    doc["requested"]["age"] = -50.0
    fresh = AppState(male)
    before = fresh.weights.copy()
    with pytest.raises(BodyShapeError, match="session requests age = -50"):
        fresh.load_session(doc)
    np.testing.assert_array_equal(fresh.weights, before)


def test_mix_shares_within_the_tolerance_are_reported_summing_to_one(capsys):
    from bodyshape_app.population.limits import parse_mix

    mix = parse_mix("male=0.5000005,female=0.5000005", ("male", "female"))
    assert sum(mix.values()) == pytest.approx(1.0, abs=1e-15)
    assert main(["accommodate", "--limit", "stature<=1.8",
                 "--mix", "male=0.5000005,female=0.5000005"]) == 0
    out = capsys.readouterr().out
    assert "1.000001" not in out and "0.5000005" not in out


def test_accommodate_reads_its_pose_file_before_printing_the_shares(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"skeleton_type": ["default"], "bone_rotations": {}}))
    code = main(["accommodate", "--model", "female", "--limit", "stature<=1.75",
                 "--pose", str(bad), "-o", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert code == 2 and "inside" not in out and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
