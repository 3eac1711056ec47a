"""Pick the named anthropometric landmarks on the hm08 template.

Each landmark is one template vertex, chosen by a geometric rule on the
average body relative to MakeHuman's skeleton joints (the joint cubes of
``base.obj``) and to the targets that move a known feature (the navel, the
nipples).  The rules are code so that the landmark file is reproducible:
``bodyshape-build import-makehuman`` writes ``assets/landmarks.json``.
"""

from __future__ import annotations

import json

import numpy as np

from bodyshape_app.core.atomic import write_text

# Description of every landmark, in the ISO 7250 / ANSUR sense.
DESCRIPTIONS = {
    "top_of_head": "Vertex: the highest point of the head (stature).",
    "tragion": "The notch just above the tragus of the ear.",
    "euryon": "The most lateral point of the head above the ear (head breadth).",
    "acromion": "The lateral tip of the shoulder blade's acromial process, top of the shoulder.",
    "radiale": "The top of the head of the radius, at the outside of the elbow.",
    "stylion": "The tip of the radius' styloid process, thumb side of the wrist.",
    "iliocristale": "The most lateral point of the iliac crest (hip breadth).",
    "trochanterion": "The top of the femur's greater trochanter, side of the hip.",
    "crotch": "The lowest point of the crotch, between the legs (leg length).",
    "knee": "Mid-patella, the front of the knee cap.",
    "lateral_malleolus": "The outer ankle bone's most lateral point.",
    "cervicale": "The tip of the 7th cervical vertebra, back of the neck base.",
    "suprasternale": "The jugular notch at the top of the breastbone.",
    "omphalion": "The centre of the navel (waist height).",
    "bust_point": "The nipple: the most anterior point of the breast (chest girth height).",
    "buttock_point": "The most posterior point of the buttocks (hip girth height).",
    "neck_front": "Front of the neck just below the larynx (neck girth).",
    "axilla": "The armpit's highest point, under the shoulder joint (axilla height).",
    "tenth_rib": "The lowest point of the 10th rib at the side of the trunk (tenth rib height).",
    "lateral_femoral_epicondyle": "The femur's lateral epicondyle: the outer side of the knee.",
    "tibiale": "The top of the tibia's medial condyle: the inner side of the knee joint line.",
    "olecranon": "The point of the elbow: the back of the elbow joint.",
    "ulnar_stylion": "The tip of the ulna's styloid process, little-finger side of the wrist.",
    "dactylion": "The tip of the middle finger.",
    "metacarpale_ii": "The knuckle of the index finger, thumb side of the hand (hand breadth).",
    "metacarpale_v": "The knuckle of the little finger, outer side of the hand (hand breadth).",
    "pternion": "The most posterior point of the heel (foot length).",
    "acropodion": "The tip of the longest toe (foot length).",
    "metatarsale_tibiale": "The inner side of the foot at the big toe's ball (foot breadth).",
    "metatarsale_fibulare": "The outer side of the foot at the little toe's ball (foot breadth).",
    "glabella": "The most anterior point of the forehead between the brow ridges (head length).",
    "opisthocranion": "The most posterior point of the back of the head (head length).",
    "zygion": "The most lateral point of the cheekbone's arch (bizygomatic breadth).",
    "neck_lateral": "Where the side of the neck meets the top of the shoulder (shoulder length).",
    "waist_back": "The back's midline at the navel's height (waist back length, crotch lengths).",
}

#: The 10th rib's lowest point lies this share of the way from the iliac
#: crest up to the bust point: ANSUR II's mean heights put it at 0.26 (men)
#: and 0.34 (women) of that interval.
TENTH_RIB_FRACTION = 0.3


def _slab(verts: np.ndarray, point: np.ndarray, axis: np.ndarray,
          half: float = 0.01, radius: float = 0.12) -> np.ndarray:
    """Vertices in a thin slab through ``point`` perpendicular to ``axis``.

    Only vertices within ``radius`` of ``point`` count, so the slab cuts one
    limb and not its neighbours.
    """
    axis = axis / np.linalg.norm(axis)
    rel = verts - point
    on = (np.abs(rel @ axis) < half) & (np.linalg.norm(rel, axis=1) < radius)
    idx = np.where(on)[0]
    if len(idx) == 0:
        raise RuntimeError("empty slab")
    return idx


def _extreme(verts: np.ndarray, idx: np.ndarray, direction) -> int:
    """The vertex of ``idx`` farthest along ``direction`` from their centroid."""
    d = np.asarray(direction, float)
    c = verts[idx].mean(axis=0)
    return int(idx[np.argmax((verts[idx] - c) @ d)])


def pick_landmarks(body) -> list[dict]:
    """Pick every landmark on the average body of ``body`` (a MakeHumanBody).

    Returns
    -------
    list of dict
        ``{"name", "vertex", "description"}``, left/right landmarks as
        ``name_left`` / ``name_right`` (+X is the body's left).
    """
    v = body.vertices(floor=True)
    j = {k: p.copy() for k, p in body.joints.items()}
    # The joints were taken on the raw base mesh; the average body's floor is
    # where the base's is (its blended targets are zero), so no shift.
    mirror = body.mirror
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    mid = np.abs(x) < 2e-3
    out: dict[str, int] = {}

    out["top_of_head"] = int(np.argmax(y))

    # Head: ear points from the head joint outwards; tragion at ear height in
    # front of the ear, euryon the widest point of the skull above it.
    head = j["head"]
    head_region = np.where((y > head[1] - 0.02) & (y < head[1] + 0.12))[0]
    band = head_region[(y[head_region] > head[1] + 0.04) & (y[head_region] < head[1] + 0.10)
                       & (np.abs(z[head_region] - head[2]) < 0.05)]
    out["euryon_left"] = int(band[np.argmax(x[band])])
    ear = head_region[(np.abs(y[head_region] - (head[1] + 0.015)) < 0.015)]
    front_of_ear = ear[(x[ear] > 0.05)]
    # The tragion: the lateral point closest to the ear's front edge.
    cand = front_of_ear[np.argsort(-x[front_of_ear])[:40]]
    out["tragion_left"] = int(cand[np.argmax(z[cand])])

    # Shoulder: acromion is the skin point straight above the shoulder joint,
    # moved out to where the shoulder's top turns down into the arm.
    sh = j["l-shoulder"]
    hip = j["l-upper-leg"]
    # Above the shoulder joint the arm no longer widens the body: the most
    # lateral point there is the shoulder's top-outer corner.
    near_sh = np.where((np.linalg.norm(v - sh, axis=1) < 0.10) & (y > sh[1] + 0.015))[0]
    out["acromion_left"] = _extreme(v, near_sh, [1.0, 0.25, 0.0])
    # Elbow: out from the joint, perpendicular to the arm in the frontal
    # plane (lateral-up).
    el = j["l-elbow"]
    arm_dir = (el - sh) / np.linalg.norm(el - sh)
    lateral = np.cross(arm_dir, [0, 0, 1.0])
    lateral *= np.sign(lateral[0])
    out["radiale_left"] = _extreme(v, _slab(v, el, arm_dir, radius=0.08), lateral)
    # The wrist is the arm's narrowest section between the elbow and the
    # hand, searched along the axis from the elbow to the fingertip (the joint
    # cubes sit a few centimetres off the skin's wrist); the stylion is its
    # point towards the thumb.
    arm = np.where((x > sh[0] + 0.03) & (y > hip[1]))[0]
    c0 = v[arm].mean(axis=0)
    fore = np.linalg.svd(v[arm] - c0, full_matrices=False)[2][0]
    fore *= np.sign(fore[0])
    s_arm = (v[arm] - c0) @ fore
    bins = np.arange(s_arm.min(), s_arm.max(), 0.012)
    radii, members = [], []
    for lo in bins:
        m = arm[(s_arm >= lo) & (s_arm < lo + 0.012)]
        c = v[m].mean(axis=0) if len(m) else c0
        radii.append(np.linalg.norm((v[m] - c) - np.outer((v[m] - c) @ fore, fore), axis=1).mean()
                     if len(m) >= 6 else np.inf)
        members.append(m)
    radii = np.array(radii)
    # The wrist: the narrowest ring in the distal half of the arm.
    distal = np.arange(len(bins)) > len(bins) // 2
    k = int(np.argmin(np.where(distal, radii, np.inf)))
    wrist_idx = members[k]
    wrist_c = v[wrist_idx].mean(axis=0)
    thumb = j["l-finger-1-2"] - wrist_c
    thumb -= fore * (thumb @ fore)
    out["stylion_left"] = _extreme(v, wrist_idx, thumb)

    # Pelvis: iliac crest about 10 cm above the hip joints, the most lateral
    # torso point there; trochanter at the hip joint's height.
    torso = np.abs(x) < hip[0] + 0.12
    crest_band = np.where(torso & (np.abs(y - (hip[1] + 0.10)) < 0.008) & (np.abs(z - hip[2]) < 0.06))[0]
    out["iliocristale_left"] = int(crest_band[np.argmax(x[crest_band])])
    troch_band = np.where(torso & (np.abs(y - (hip[1] - 0.03)) < 0.008) & (np.abs(z - hip[2]) < 0.06))[0]
    out["trochanterion_left"] = int(troch_band[np.argmax(x[troch_band])])

    # Crotch: the lowest midline vertex of the pelvis.
    pelvis_mid = np.where(mid & (y > 0.5) & (y < hip[1]))[0]
    out["crotch"] = int(pelvis_mid[np.argmin(y[pelvis_mid])])

    kn = j["l-knee"]
    out["knee_left"] = _extreme(v, _slab(v, kn, np.array([0, 1.0, 0]), radius=0.1), [0, 0, 1.0])
    an = j["l-ankle"]
    out["lateral_malleolus_left"] = _extreme(
        v, _slab(v, an, np.array([0, 1.0, 0]), radius=0.07), [1.0, 0, 0])

    # Neck base: cervicale behind, suprasternale in front, on the midline at
    # the neck joint's height; neck_front a third of the way up the neck.
    nk = j["neck"]
    back = np.where(mid & (np.abs(y - nk[1]) < 0.02) & (z < nk[2]))[0]
    out["cervicale"] = int(back[np.argmin(z[back])])
    front = np.where(mid & (y > nk[1] - 0.07) & (y < nk[1] + 0.01) & (z > nk[2]))[0]
    # The notch is the concave corner of the front profile where the neck
    # meets the chest coming forward below it: the front point least
    # anterior once lower points are favoured (z + y / 2 least; the neck's
    # own hollow, a few centimetres higher, is not the breastbone's top).
    out["suprasternale"] = int(front[np.argmin(z[front] + 0.5 * (y[front] - nk[1]))])
    # The neck girth's front point, 3-5 cm above the neck's lower front (the
    # front point least anterior once higher points are favoured).
    low_neck = front[np.argmin(z[front] - 0.5 * (y[front] - nk[1]))]
    neck_col = np.where(mid & (z > nk[2]) & (y > y[low_neck] + 0.03)
                        & (y < y[low_neck] + 0.05))[0]
    out["neck_front"] = int(neck_col[np.argmin(y[neck_col])])

    # Navel and nipples: the vertices their own targets move the most.
    out["omphalion"] = _target_centre(body, "stomach-navel-in|out", v, midline=True)
    out["bust_point_left"] = _target_centre(body, "nipple-point-decr|incr", v, side=+1)

    # Buttock point: the most posterior point of the left buttock between the
    # hip joint and the crotch.
    butt = np.where((x > 0.01) & (x < hip[0] + 0.05) & (y > y[out["crotch"]])
                    & (y < hip[1] + 0.02))[0]
    out["buttock_point_left"] = int(butt[np.argmin(z[butt])])

    _more_landmarks(v, j, out, sh=sh, el=el, arm_dir=arm_dir, wrist_idx=wrist_idx,
                    thumb=thumb, hip=hip, kn=kn, torso=torso)

    # Right-hand twins through MakeHuman's mirror table.
    for name in [n for n in out if n.endswith("_left")]:
        out[name[:-5] + "_right"] = int(mirror[out[name]])

    result = []
    for name in sorted(out):
        base = name.removesuffix("_left").removesuffix("_right")
        side = " (left)" if name.endswith("_left") else " (right)" if name.endswith("_right") else ""
        result.append({"name": name, "vertex": out[name],
                       "description": DESCRIPTIONS[base] + side})
    return result


def _more_landmarks(v, j, out, *, sh, el, arm_dir, wrist_idx, thumb, hip, kn, torso) -> None:
    """The landmarks of the ANSUR II standing set beyond the first twelve
    measurements' (issue 12), added to ``out`` in place (left side and midline)."""
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    mid = np.abs(x) < 2e-3
    # Armpit: straight below the shoulder joint the body's surface is the
    # armpit's vault; its highest point there is the axilla.
    col = np.where((np.abs(x - sh[0]) < 0.012) & (np.abs(z - sh[2]) < 0.03) & (y < sh[1]))[0]
    out["axilla_left"] = int(col[np.argmax(y[col])])
    # Tenth rib: the trunk's most lateral point at its height (see TENTH_RIB_FRACTION).
    crest, bust = v[out["iliocristale_left"]], v[out["bust_point_left"]]
    rib_y = crest[1] + TENTH_RIB_FRACTION * (bust[1] - crest[1])
    rib_band = np.where(torso & (np.abs(y - rib_y) < 0.008) & (np.abs(z - hip[2]) < 0.06))[0]
    out["tenth_rib_left"] = int(rib_band[np.argmax(x[rib_band])])
    # Knee sides at the knee joint's height: the femur's lateral epicondyle
    # out, the tibia's medial condyle in, 2 cm lower at the joint line.
    up = np.array([0, 1.0, 0])
    out["lateral_femoral_epicondyle_left"] = _extreme(v, _slab(v, kn, up, radius=0.1), [1.0, 0, 0])
    out["tibiale_left"] = _extreme(v, _slab(v, kn - [0, 0.02, 0], up, radius=0.1), [-1.0, 0, 0])
    # Elbow point: the back of the elbow slab (the forearm bends forward).
    back = np.array([0, 0, -1.0]) - arm_dir * (-arm_dir[2])
    out["olecranon_left"] = _extreme(v, _slab(v, el, arm_dir, radius=0.08), back)
    # The wrist's little-finger side, opposite the stylion on the same ring.
    out["ulnar_stylion_left"] = _extreme(v, wrist_idx, -thumb)
    # Middle fingertip: the farthest skin along the finger past its last joint.
    f1, f4 = j["l-finger-3-1"], j["l-finger-3-4"]
    tip = np.where(np.linalg.norm(v - f4, axis=1) < 0.03)[0]
    out["dactylion_left"] = int(tip[np.argmax((v[tip] - f4) @ (f4 - f1))])
    # Knuckles II and V: the hand's sides at the finger roots, each the
    # extreme away from the other.
    k2, k5 = j["l-finger-2-1"], j["l-finger-5-1"]
    near2 = np.where(np.linalg.norm(v - k2, axis=1) < 0.025)[0]
    near5 = np.where(np.linalg.norm(v - k5, axis=1) < 0.025)[0]
    out["metacarpale_ii_left"] = int(near2[np.argmax((v[near2] - k2) @ (k2 - k5))])
    out["metacarpale_v_left"] = int(near5[np.argmax((v[near5] - k5) @ (k5 - k2))])
    # Foot: heel back and toe tip; the ball's inner and outer sides at the
    # first and fifth toes' root joints.
    foot = np.where((x > 0.05) & (y < j["l-ankle"][1]))[0]
    out["pternion_left"] = int(foot[np.argmin(z[foot])])
    out["acropodion_left"] = int(foot[np.argmax(z[foot])])
    t1, t5 = j["l-toe-1-1"], j["l-toe-5-1"]
    ball1 = foot[np.abs(z[foot] - t1[2]) < 0.01]
    ball5 = foot[np.abs(z[foot] - t5[2]) < 0.01]
    out["metatarsale_tibiale_left"] = int(ball1[np.argmin(x[ball1])])
    out["metatarsale_fibulare_left"] = int(ball5[np.argmax(x[ball5])])
    # Head: glabella the most anterior midline point just above the eyes,
    # opisthocranion the most posterior midline point above them (the skull,
    # not the neck); zygion the widest cheekbone point below the eye, in
    # front of the ear.
    eye = j["l-eye"]
    brow = np.where(mid & (y > eye[1] + 0.005) & (y < eye[1] + 0.03))[0]
    out["glabella"] = int(brow[np.argmax(z[brow])])
    skull = np.where(mid & (y > eye[1]))[0]
    out["opisthocranion"] = int(skull[np.argmin(z[skull])])
    cheek = np.where((y > eye[1] - 0.025) & (y < eye[1] - 0.005)
                     & (z > v[out["tragion_left"], 2] + 0.01) & (x > 0))[0]
    out["zygion_left"] = int(cheek[np.argmax(x[cheek])])
    # Neck point: the corner where the neck's side turns into the top of the
    # shoulder, in the frontal slab through the neck: the concave corner of
    # that profile is where x + y is least.
    nk = j["neck"]
    prof = np.where((np.abs(z - nk[2]) < 0.015) & (x > 0.02) & (x < v[out["acromion_left"], 0])
                    & (y > sh[1]) & (y < nk[1] + 0.06))[0]
    out["neck_lateral_left"] = int(prof[np.argmin(x[prof] + y[prof])])
    # Back waist: the back's midline vertex nearest the navel's height.
    om = v[out["omphalion"]]
    back_mid = np.where(mid & (z < om[2] - 0.08) & (np.abs(y - om[1]) < 0.05))[0]
    out["waist_back"] = int(back_mid[np.argmin(np.abs(y[back_mid] - om[1]))])


def _target_centre(body, modifier: str, v: np.ndarray, midline: bool = False,
                   side: int = 0) -> int:
    """The vertex that a local modifier's target moves the most."""
    j = body.jacobian({}, {modifier: 0.0}, [], [modifier])[:, 0].reshape(-1, 3)
    mag = np.linalg.norm(j, axis=1)
    if midline:
        mag = np.where(np.abs(v[:, 0]) < 2e-3, mag, 0)
    if side:
        mag = np.where(np.sign(v[:, 0]) == side, mag, 0)
    return int(np.argmax(mag))


def write_landmarks(landmarks: list[dict], path) -> None:
    """Write the landmark list as JSON (atomically)."""
    doc = {"format_version": 1, "template": "MakeHuman hm08 body (13,380 vertices)",
           "convention": "vertex indices into the template; +X is the body's left",
           "landmarks": landmarks}
    write_text(path, json.dumps(doc, indent=1) + "\n")
