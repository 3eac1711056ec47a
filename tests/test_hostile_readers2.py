"""Hostile input, round two, for the readers and meshes (issue 20, items 4, 5, 8,
12 and 15's STL message).

- 4: the JSON depth pre-check is one linear pass (a long string cost ~125
  bytes a character), a MemoryError in a reader is one BodyShapeError line,
  and a model's metadata strings are capped;
- 5: a body mesh far over any body file is refused before it is read; a
  large scan is read in bounded memory, subsampled;
- 8: no mesh or scan reader opens a side file (a FIFO there hung them);
- 12: a mesh with a body's vertex count is a body only with the template's
  triangles (renumbered ones are put back in order), standing, not mirrored,
  of a body's volume; a session's individual is judged the same way;
- 15: STL errors count triangles.

Every hostile file is built here, in ``tmp_path``; where memory is the
point the command runs in a child under an address-space cap.
"""

import io
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import bodyshape_app.core.readers as readers
from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import MESH_LIMIT, read_body, read_mesh, write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.model_file import MAX_METADATA_STRING, read_model
from bodyshape_app.app.session import read_session, validate_session
from bodyshape_app.app.state import AppState
from bodyshape_app.mesh.template import load_template
from hostile import (REPO, assert_clean_exit, limit_memory, members, npy_of, run_cli, run_main,
                     tiny_model, write_zip)
from bodyshape_app.fitting import scan_stream
from bodyshape_app.fitting.scan import read_scan, write_point_cloud

EXAMPLES = int(os.environ.get("BODYSHAPE_FUZZ_EXAMPLES", "25"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])
#: The address-space cap of the children below: Python with numpy, scipy and
#: trimesh loaded maps ~0.5 GiB; the old depth check needed 1.8 GB for a
#: 14M-character string, trimesh 3.65 GB for a 686 MB PLY.
CHILD_MEMORY = 1 << 30


@pytest.fixture(scope="module")
def female():
    return ShapeModel.load("female")


@pytest.fixture(scope="module")
def body(female):
    return female.vertices(np.zeros(female.n_components))


def _run_code(code: str, memory: int):
    """Run Python ``code`` in a child under an address-space cap (as run_cli does)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=300, preexec_fn=limit_memory(memory))


def one_error_line(proc, *words):
    """Exit 2, one ``error:`` line holding each of ``words``, no traceback."""
    assert_clean_exit(proc, ok=(2,))
    line = next(ln for ln in proc.stderr.splitlines() if ": error: " in ln)
    for w in words:
        assert w in line, line
    return line


class no_hang:
    """Fail, instead of blocking forever, if the block runs past ``seconds``."""

    def __init__(self, seconds: int = 60):
        self.seconds = seconds

    def __enter__(self):
        def fail(*_):
            raise AssertionError(f"still blocked after {self.seconds} s")
        self.old = signal.signal(signal.SIGALRM, fail)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


# --------------------------------------------------------------------------
# 4. JSON depth, memory errors, metadata strings

def _depth(x) -> int:
    if isinstance(x, list):
        return 1 + max((_depth(y) for y in x), default=0)
    if isinstance(x, dict):
        return 1 + max((_depth(y) for y in x.values()), default=0)
    return 0


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(alphabet=st.sampled_from('ab"\\[]{}\n\u00e9\u20ac'), max_size=12),
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.text(alphabet=st.sampled_from('k"\\[{'), max_size=4), inner,
                      max_size=4),
    max_leaves=30)


@FUZZ
@given(doc=_JSON, chunk=st.integers(1, 9), ascii_only=st.booleans())
def test_json_depth_is_the_documents_depth_whatever_the_chunks(doc, chunk, ascii_only,
                                                             monkeypatch):
    # Small chunks put escapes, quotes and multi-byte characters across their
    # boundaries: the carried state must make them no different.
    monkeypatch.setattr(readers, "_DEPTH_CHUNK", chunk)
    text = json.dumps(doc, ensure_ascii=ascii_only)
    assert readers.json_depth(text) == _depth(doc)
    assert readers.json_depth(text.encode()) == _depth(doc)


def test_json_depth_of_escapes_at_every_position(monkeypatch):
    """Runs of backslashes before a quote, cut by a chunk boundary anywhere."""
    for n in range(7):
        text = '["' + "\\\\" * n + '\\"[[", [[' + "]]]"
        assert readers.json_depth(text) == 3, text
        for chunk in range(1, len(text) + 1):
            monkeypatch.setattr(readers, "_DEPTH_CHUNK", chunk)
            assert readers.json_depth(text) == 3, (text, chunk)


def test_deep_nesting_is_still_refused_before_parsing(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(BodyShapeError, match="nested deeper than 64"):
        readers.load_json(path)


@pytest.mark.slow
def test_a_long_string_in_a_session_loads_in_bounded_memory(tmp_path, female):
    """The issue's 228 MB session took 21 GB in the depth check's regex; a
    40 MB one here (escapes and all) is checked and read under a 1 GiB cap."""
    state = AppState(female)
    state.save_session(tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    doc["source"] = 'a\\"[{' * 8_000_000
    (tmp_path / "s.json").write_text(json.dumps(doc))
    assert (tmp_path / "s.json").stat().st_size > 40 << 20
    code = textwrap.dedent(f"""
        from bodyshape_app.app.session import read_session
        doc = read_session({str(tmp_path / "s.json")!r})
        print(len(doc["source"]))
    """)
    proc = _run_code(code, CHILD_MEMORY)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == [str(len(doc["source"]))]


@pytest.mark.slow
def test_a_session_too_large_for_memory_is_one_line(tmp_path):
    """A 200 MB session of numbers, read under a cap that leaves too little
    memory to parse it: one BodyShapeError line, not a MemoryError."""
    path = tmp_path / "big.json"
    with open(path, "w") as fh:
        fh.write('{"format": "bodyshape-session", "format_version": 1, "model": "male", '
                 '"weights": [')
        fh.write("0.123456789, " * (200_000_000 // 13))
        fh.write("0]}")
    code = textwrap.dedent(f"""
        import sys
        from bodyshape_app.core.errors import BodyShapeError
        from bodyshape_app.app.session import read_session
        try:
            read_session({str(path)!r})
        except BodyShapeError as exc:
            sys.exit(f"error: {{exc}}")
    """)
    proc = _run_code(code, CHILD_MEMORY)
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr, proc.stderr[-2000:]
    assert proc.returncode == 1 and "not enough memory to read the session file" in proc.stderr


def test_a_memory_error_in_any_json_reader_is_a_bodyshape_error(tmp_path, monkeypatch):
    path = tmp_path / "x.json"
    path.write_text('{"a": [1, 2, 3]}')

    def exhausted(*_, **__):
        raise MemoryError
    monkeypatch.setattr(readers.json, "loads", exhausted)
    with pytest.raises(BodyShapeError, match="not enough memory to read the pose file"):
        readers.load_json(path, what="pose file")
    monkeypatch.undo()
    monkeypatch.setattr(readers, "_read_at_most", exhausted)
    with pytest.raises(BodyShapeError, match="not enough memory to read the batch CSV"):
        readers.read_bytes_capped(path, 1 << 20, "batch CSV")


def _tiny_with(tmp_path, name, **changes):
    """The tiny model with metadata fields changed (written as a hostile
    tool would: save_model refuses what read_model refuses)."""
    files = members(tiny_model(tmp_path / "tiny.npz"))
    meta = json.loads(str(np.load(io.BytesIO(files["metadata.npy"]))[()]))
    meta.update(changes)
    files["metadata.npy"] = npy_of(np.array(json.dumps(meta)))
    return write_zip(tmp_path / name, files)


@pytest.mark.slow
def test_a_14m_character_metadata_string_is_refused_in_bounded_memory(tmp_path):
    path = _tiny_with(tmp_path, "long.npz", description="x" * 14_000_000)
    proc = run_cli("bodyshape_app.cli", "info", str(path), memory=CHILD_MEMORY)
    one_error_line(proc, "metadata 'description'", f"{MAX_METADATA_STRING} characters")


def test_a_long_string_deep_in_the_metadata_is_named(tmp_path):
    path = _tiny_with(tmp_path, "ids.npz",
                      subject_ids=["a", "b", "c" * (MAX_METADATA_STRING + 1)])
    from bodyshape_app.cli.commands import main as cli_main
    proc = run_main(cli_main, "info", str(path))
    one_error_line(proc, "metadata 'subject_ids'[2] is longer than")
    # Exactly at the cap is accepted.
    path = _tiny_with(tmp_path, "ok.npz", description="d" * MAX_METADATA_STRING)
    assert read_model(path)[1]["description"] == "d" * MAX_METADATA_STRING


# --------------------------------------------------------------------------
# 5. Size caps: body meshes refused up front, scans read in bounded memory

@pytest.mark.slow
@pytest.mark.parametrize("suffix", ["ply", "obj", "stl", "glb"])
def test_a_mesh_far_over_any_body_file_is_refused_before_reading(tmp_path, suffix):
    """A 686 MB PLY took trimesh to 3.65 GB: now refused on its size (a
    sparse file here: nothing is written, nothing should be read)."""
    path = tmp_path / f"huge.{suffix}"
    with open(path, "wb") as fh:
        fh.write(b"ply\n" if suffix == "ply" else b"v 0 0 0\n")
        fh.truncate(700 << 20)
    out = tmp_path / "out"
    for argv in (["measure", str(path)],
                 ["edit", str(path), "--model", "female", "--set", "weight=70",
                  "-o", str(out / "e.ply")],
                 ["render", "--mesh", str(path), "-o", str(out / "r.png")]):
        proc = run_cli("bodyshape_app.cli", *argv, memory=CHILD_MEMORY)
        one_error_line(proc, "700.0 MiB", f"{MESH_LIMIT >> 20}.0 MiB accepted")
    assert not out.exists()


@pytest.mark.slow
def test_the_largest_body_files_fit_under_the_cap(tmp_path, body, female):
    for fmt in ("obj", "ply", "stl", "glb"):
        path = write_mesh(tmp_path / f"fine.{fmt}", body, female.faces, resolution="fine",
                          rig="default" if fmt == "glb" else None)
        assert path.stat().st_size < MESH_LIMIT / 4, (fmt, path.stat().st_size)
        np.testing.assert_allclose(read_body(path), body, atol=1e-5)


def test_the_window_refuses_a_huge_individual_and_keeps_its_body(tmp_path, female):
    path = tmp_path / "huge.obj"
    with open(path, "wb") as fh:
        fh.truncate(MESH_LIMIT + 1)
    state = AppState(female)
    before = state.weights.copy()
    with pytest.raises(BodyShapeError, match="larger than the 64.0 MiB accepted"):
        state.load_individual(path)
    np.testing.assert_array_equal(state.weights, before)


def _binary_ply_header(count: int, props=("x", "y", "z")) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {count}",
             *(f"property float {p}" for p in props), "end_header"]
    return ("\n".join(lines) + "\n").encode()


@pytest.mark.slow
def test_a_large_binary_scan_is_subsampled_in_bounded_memory(tmp_path):
    """A 300 MB point cloud (25M points) is read under the 1 GiB cap, one
    point in 13 kept (the 2,000,000-point budget), not refused."""
    path = tmp_path / "big.ply"
    n = 25_000_000
    header = _binary_ply_header(n)
    rng = np.random.default_rng(0)
    with open(path, "wb") as fh:
        fh.write(header)
        for _ in range(n // 1_000_000):
            fh.write(rng.normal(size=(1_000_000, 3)).astype("<f4").tobytes())
    code = textwrap.dedent(f"""
        from bodyshape_app.fitting.scan import read_scan
        s = read_scan({str(path)!r})
        print(len(s.points), s.normals is None, "|".join(s.notes))
    """)
    proc = _run_code(code, CHILD_MEMORY)
    assert proc.returncode == 0, proc.stderr[-2000:]
    count, no_normals, notes = proc.stdout.strip().split(" ", 2)
    assert int(count) == -(-n // 13) <= scan_stream.POINT_BUDGET and no_normals == "True"
    assert "25,000,000 vertices were subsampled, one in 13 kept" in notes


def test_streamed_scans_are_the_files_points(tmp_path, monkeypatch):
    """The chunked readers keep exactly every k-th point (PLY with normals,
    STL corners with their triangle's normal), across chunk boundaries."""
    import bodyshape_app.fitting.scan as scan
    rng = np.random.default_rng(1)
    pts, nrm = rng.normal(size=(20_000, 3)), rng.normal(size=(20_000, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    write_point_cloud(tmp_path / "pc.ply", pts, nrm)
    sphere = trimesh.creation.icosphere(5)
    sphere.export(tmp_path / "s.stl")
    monkeypatch.setattr(scan, "SCAN_IN_MEMORY", 1000)            # stream both
    monkeypatch.setattr(scan_stream, "POINT_BUDGET", 5000)
    monkeypatch.setattr(scan_stream, "CHUNK", 4096)
    s = read_scan(tmp_path / "pc.ply")
    np.testing.assert_allclose(s.points, pts[::4].astype(np.float32))
    np.testing.assert_allclose(s.normals, nrm[::4].astype(np.float32))
    assert "one in 4 kept" in s.notes[0]
    s = read_scan(tmp_path / "s.stl")
    step = -(-3 * len(sphere.faces) // 5000)     # 20,480 triangles, 3 corners each: 13
    np.testing.assert_allclose(s.points, sphere.triangles[::step].reshape(-1, 3), atol=1e-6)
    np.testing.assert_allclose(np.repeat(sphere.face_normals[::step], 3, axis=0), s.normals,
                               atol=1e-5)
    assert f"one in {step} kept" in s.notes[0]
    # An OBJ streams its v lines (chunks cut lines anywhere), faces unread.
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in pts]
    (tmp_path / "pc.obj").write_text("# scan\nvn 0 0 1\n" + "\nf 1 2 3\n".join(lines) + "\n")
    s = read_scan(tmp_path / "pc.obj")
    np.testing.assert_allclose(s.points, pts[::4], atol=1e-6)
    assert s.normals is None and "20,000 vertices were subsampled, one in 4 kept" in s.notes[0]


def test_a_scan_header_cannot_declare_more_than_the_file_holds(tmp_path, monkeypatch):
    import bodyshape_app.fitting.scan as scan
    path = tmp_path / "liar.ply"
    path.write_bytes(_binary_ply_header(10**12) + b"\0" * 12_000)
    monkeypatch.setattr(scan, "SCAN_IN_MEMORY", 1000)
    with pytest.raises(BodyShapeError, match="declares 1,000,000,000,000 vertices of 12 "
                                             "bytes; the file holds at most 1,000"):
        read_scan(path)
    # A large scan in another format is refused by name and size, not read.
    text = tmp_path / "big.off"
    text.write_text("OFF\n" + "0 0 0\n" * 200)
    with pytest.raises(BodyShapeError, match="read only as binary PLY or STL, or OBJ"):
        read_scan(text)


# --------------------------------------------------------------------------
# 8. Side files are never opened

def _glb_with_outside_buffer(src, dst, uri):
    data = src.read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    doc = json.loads(data[20:20 + jlen])
    doc["buffers"][0]["uri"] = uri
    chunk = json.dumps(doc).encode()
    chunk += b" " * (-len(chunk) % 4)
    dst.write_bytes(b"glTF" + struct.pack("<II", 2, 20 + len(chunk))
                    + struct.pack("<I", len(chunk)) + b"JSON" + chunk)
    return dst


@pytest.mark.slow
def test_fifo_side_files_do_not_hang_measure(tmp_path, body, female):
    os.mkfifo(tmp_path / "body.mtl")
    os.mkfifo(tmp_path / "side.bin")
    obj = write_mesh(tmp_path / "plain.obj", body, female.faces)
    (tmp_path / "body.obj").write_text("mtllib body.mtl\n" + obj.read_text())
    glb = _glb_with_outside_buffer(write_mesh(tmp_path / "plain.glb", body, female.faces),
                                   tmp_path / "body.glb", "side.bin")
    proc = run_cli("bodyshape_app.cli", "measure", str(tmp_path / "body.obj"), timeout=120)
    assert_clean_exit(proc, ok=(0,))
    assert "stature" in proc.stdout
    proc = run_cli("bodyshape_app.cli", "measure", str(glb), timeout=120)
    one_error_line(proc, "refers to the side file 'side.bin'", "self-contained")
    with no_hang():
        s = read_scan(tmp_path / "body.obj")   # the scan reader too: materials ignored
    np.testing.assert_array_equal(s.points, read_scan(obj).points)


@FUZZ
@given(uri=st.sampled_from(["side.bin", "../side.bin", "/dev/zero", "fifo", "link",
                            "sub/../fifo", "", "file:///dev/zero"])
       | st.text(max_size=30))
@example(uri="fifo")                 # a FIFO beside the file: trimesh's resolver blocked
@example(uri="link")                 # a link to /dev/zero: it read forever
@example(uri="../side.bin")
def test_no_glb_buffer_uri_is_opened(tmp_path_factory, uri):
    d = tmp_path_factory.mktemp("glb")
    if not (d / "fifo").exists():
        os.mkfifo(d / "fifo")
        os.symlink("/dev/zero", d / "link")
    female = ShapeModel.load("female")
    plain = write_mesh(d / "plain.glb", female.vertices(np.zeros(female.n_components)),
                       female.faces)
    glb = _glb_with_outside_buffer(plain, d / "hostile.glb", uri)
    with no_hang(60):
        with pytest.raises(BodyShapeError) as err:
            read_body(glb)
    assert "\n" not in str(err.value) and len(str(err.value)) < 1000


# --------------------------------------------------------------------------
# 12. A body's triangles, orientation and volume

def _permuted(v, faces, seed=0):
    """The same mesh with its vertices renumbered: (v', faces') with
    v'[perm[i]] = v[i] and the faces relabelled to match."""
    perm = np.random.default_rng(seed).permutation(len(v))
    out = np.empty_like(v)
    out[perm] = v
    return out, perm[faces]


def test_a_renumbered_body_is_read_in_template_order(tmp_path, body, female):
    for fmt in ("obj", "ply"):
        v, f = _permuted(body, female.faces)
        path = tmp_path / f"renumbered.{fmt}"
        trimesh.Trimesh(v, f, process=False).export(path)
        np.testing.assert_allclose(read_body(path), body, atol=1e-5)
    proc = run_main(main, "measure", str(path))
    assert proc.returncode == 0
    weight = next(ln for ln in proc.stdout.splitlines() if ln.split()[:1] == ["weight"])
    assert 40 < float(weight.split()[1]) < 120, weight


def test_a_body_count_of_vertices_with_other_triangles_is_refused(tmp_path, body, female):
    """The issue's 1,588 kg: the file's triangles were ignored."""
    v, _ = _permuted(body, female.faces)
    scrambled = tmp_path / "scrambled.obj"       # vertices shuffled, template faces
    trimesh.Trimesh(v, female.faces, process=False).export(scrambled)
    other = tmp_path / "other.ply"               # the template's vertices, other faces
    trimesh.Trimesh(body, np.roll(female.faces, 1, axis=0)[:-5], process=False).export(other)
    cloud = tmp_path / "cloud.ply"               # a body's points and no faces at all
    trimesh.PointCloud(body).export(cloud)
    for path, message in ((scrambled, "not in the template's order"),
                          (other, "not its triangles"), (cloud, "no triangle mesh")):
        with pytest.raises(BodyShapeError, match=message):
            read_body(path)
        out = tmp_path / "e.ply"
        proc = run_main(main, "edit", str(path), "--model", "female", "--set", "weight=70",
                        "-o", str(out))
        one_error_line(proc, message)
        assert not out.exists()


def test_a_mirrored_body_is_refused_everywhere(tmp_path, body, female):
    """The issue's -79.6 kg body."""
    path = write_mesh(tmp_path / "mirror.ply", body * [-1, 1, 1], female.faces)
    one_error_line(run_main(main, "measure", str(path)), "inside out", "mirror image")
    one_error_line(run_main(main, "edit", str(path), "--model", "female", "--set",
                            "weight=70", "-o", str(tmp_path / "e.ply")), "inside out")
    assert not (tmp_path / "e.ply").exists()
    with pytest.raises(BodyShapeError, match="inside out"):
        load_template().check_body(body * [-1, 1, 1], "body")


def test_a_flattened_body_is_refused(tmp_path, body, female):
    path = write_mesh(tmp_path / "flat.ply", body * [1, 1, 0.005], female.faces)
    line = one_error_line(run_main(main, "measure", str(path)), "encloses")
    assert "a body encloses 1 to 1,500 litres" in line


def _session_with_offset(tmp_path, female, offset):
    state = AppState(female)
    state.save_session(tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    doc["offset"] = np.round(offset, 7).tolist()
    doc["reference"] = doc["weights"]
    (tmp_path / "s.json").write_text(json.dumps(doc))
    return tmp_path / "s.json"


@pytest.mark.parametrize("name, change, message", [
    ("flattened", lambda v: v * [1, 1, 0.005], "encloses"),       # the 0.37 kg
    ("squashed", lambda v: (v - v.mean(0)) * [1, 0.1, 1] + v.mean(0), "not a standing body"),
    ("scrambled", lambda v: v[np.random.default_rng(0).permutation(len(v))] * 0.3
     + v * 0.7, "not in the template's order"),
])
def test_a_session_whose_offsets_break_the_body_is_refused(tmp_path, female, body,
                                                          name, change, message):
    """Offsets under the 1 m cap can still flatten or scramble the body:
    the session's individual is checked as measure checks a mesh."""
    offset = change(body) - body
    assert np.abs(offset).max() <= 1.0
    path = _session_with_offset(tmp_path, female, offset)
    doc = read_session(path)
    with pytest.raises(BodyShapeError, match=f"session's individual: .*{message}"):
        validate_session(doc, female)
    state = AppState(female)
    state.set_value("stature", 1.7)
    before = state.weights.copy()
    with pytest.raises(BodyShapeError, match=message):
        state.load_session(doc)
    np.testing.assert_array_equal(state.weights, before)
    assert state.offset is None


def test_a_session_with_a_real_individual_still_loads(tmp_path, female, body):
    offset = np.zeros_like(body)
    offset[:, 2] = 0.01 * np.sin(body[:, 1] * 7)      # centimetres of detail
    doc = read_session(_session_with_offset(tmp_path, female, offset))
    s = validate_session(doc, female)
    np.testing.assert_allclose(s.offset, offset, atol=1e-7)


# --------------------------------------------------------------------------
# 15. STL messages count triangles

def test_stl_errors_talk_about_triangles(tmp_path, female):
    box = tmp_path / "box.stl"
    trimesh.creation.box().export(box)
    line = one_error_line(run_main(main, "measure", str(box)), "has 12 triangles",
                          f"{len(female.faces)} (base resolution",
                          f"{4 * len(female.faces)} (fine")
    assert "vertices;" not in line
    soup = np.random.default_rng(0).normal(size=(3 * len(female.faces), 3))
    junk = tmp_path / "junk.stl"
    trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False).export(junk)
    line = one_error_line(run_main(main, "measure", str(junk)),
                          f"its {len(female.faces)} triangles", "three a triangle")
    assert f"or {len(soup)} as STL triangles" not in line


def test_mesh_read_errors_are_one_short_line(tmp_path):
    path = tmp_path / "bad.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                     + b"comment " + b"z" * 100_000 + b"\nend_header\n1\n2\n3\n")
    with pytest.raises(BodyShapeError) as err:
        read_mesh(path)
    assert "\n" not in str(err.value) and len(str(err.value)) < 400
