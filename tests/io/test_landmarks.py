"""Marker labels read as anatomical landmarks (`landmarks`), marker sets matched to a
trial through them (`marker_set.in_set_names`, `marker_joints.choose_markerset`),
clusters named by words, widths estimated where the subject's are missing, and every
marker file of the data folder read."""

import re
import warnings

import numpy as np
import pytest

from aspace_jax.core import body
from aspace_jax.io import mocap
from aspace_jax.io.mocap import conventions, landmarks, marker_joints, marker_set, markers

# label -> the landmark it names, written out by hand for each style labs use
READ = {
    # the pelvis
    "LASI": "LASI",
    "L.ASIS": "LASI",
    "L_ASIS": "LASI",
    "LeftASIS": "LASI",
    "ASIS_L": "LASI",
    "asis_left": "LASI",
    "Sub01:RASI": "RASI",
    "r.ASIS": "RASI",
    "RIAS": "RASI",
    "R.PSIS": "RPSI",
    "LIPS": "LPSI",
    "SACR": "SACR",
    "V.Sacral": "SACR",
    "VSAC": "SACR",
    "Daniel:LFWT": "LASI",  # Vicon's 41-marker set: front and back waist over the spines
    "RBWT": "RPSI",
    "LSHN": "LTIB",
    # knee
    "LKNE": "LKNE",
    "L.Knee": "LKNE",
    "R.Knee.Lat": "RKNE",
    "RLEPI": "RKNE",
    "LLFC": "LKNE",
    "LFLE": "LKNE",
    "l_knee": "LKNE",
    "LeftKnee": "LKNE",
    "KneeRight": "RKNE",
    "R.Knee.Med": "RKNM",
    "L_Medial_Knee": "LKNM",
    "RMEPI": "RKNM",
    "LMFC": "LKNM",
    "r_mknee": "RKNM",
    # ankle and foot
    "LANK": "LANK",
    "L.Ankle.Lat": "LANK",
    "LLMAL": "LANK",
    "RFAL": "RANK",
    "L_ankle": "LANK",
    "R.Ankle.Med": "RMED",
    "RMMAL": "RMED",
    "LTAM": "LMED",
    "l_mankle": "LMED",
    "RightAnkleMedial": "RMED",
    "LHEE": "LHEE",
    "R.Heel": "RHEE",
    "LHEEL": "LHEE",
    "r_calc": "RHEE",
    "RCAL": "RHEE",
    "LFCC": "LHEE",
    "LTOE": "LTOE",
    "L.Toe.Tip": "LTOE",
    "LMT2": "LTOE",
    "r_5meta": "RMT5",
    "LP1MT": "LMT1",
    # arm
    "LSHO": "LSHO",
    "R.Acromium": "RSHO",
    "L_Acromion": "LSHO",
    "R_Shoulder": "RSHO",
    "RSH": "RSHO",
    "LACR": "LSHO",
    "LELB": "LELB",
    "R_elbow_lat": "RELB",
    "RLEL": "RELB",
    "LEL": "LELB",  # a glued side before "el": the left elbow, as REL is the right
    "REL": "RELB",
    "LMEL": "LELM",
    "R_elbow_med": "RELM",
    "LWRA": "LWRA",
    "R.Wrist.Lat": "RWRA",
    "R_wrist_radius": "RWRA",
    "L.Wrist.Med": "LWRB",
    "L_wrist_ulna": "LWRB",
    "RWR": "RWRI",
    # trunk and head
    "C7": "C7",
    "CV7": "C7",
    "CLAV": "CLAV",
    "SJN": "CLAV",
    "MAN": "CLAV",
    "STRN": "STRN",
    "Sternum": "STRN",
    "SXS": "STRN",
    "T10": "T10",
    "LFHD": "LFHD",
    "Top.Head": "HEAD",
    # joint centres a lab's software wrote
    "RHJC": "RHJC",
    "L_HJC": "LHJC",
    "LKJC": "LKJC",
    # not landmarks: cluster and technical markers, model outputs
    "R.TH1": None,
    "r_thigh1": None,
    "RTB2": None,
    "R.Shank.Upper": None,
    "LKAX": None,
    "RFAradius": None,
    "LHipAngles": None,
    "x52": None,
    "*0": None,
    "R.Midfoot.Lat": None,
}


@pytest.mark.parametrize("label", sorted(READ))
def test_labels_read_as_landmarks(label):
    assert landmarks.landmark(label) == READ[label]


def test_spellings_that_differ_only_in_writing_share_a_key():
    """Markers the vocabulary does not know still match across case, separators and
    the side's style; glued letters do not (RSH2 is not R.SH2: the rule cannot tell)."""
    assert landmarks.key("r_sh2") == landmarks.key("R.SH2") == landmarks.key("Right-sh2") == "R~sh2"
    assert landmarks.key("RSH2") != landmarks.key("R.SH2")
    assert landmarks.key("L.Knee") == "LKNE"


def test_no_name_is_two_landmarks():
    names = [n for _, ns in landmarks.LANDMARKS.values() for n in ns]
    assert len(names) == len(set(names))
    # "l" + a name read as a side letter and that name (tried first) must be the same
    # landmark as the whole name: lmal is the lateral malleolus either way
    glued = {n: (landmarks.ALIASES[n], landmarks.ALIASES[n[1:]]) for n in names if n[0] in "lr" and n[1:] in names}
    assert glued == {"lmal": ("ANK", "ANK"), "lel": ("ELB", "ELB")}, glued


def _rename(names, style):
    """Every label the vocabulary knows (and every sided label it does not) rewritten in
    one style; the rest kept."""
    out = []
    for n in names:
        bare = n.rsplit(":", 1)[-1]
        lm = landmarks.landmark(bare)
        ws = landmarks.words(bare)
        if lm is not None and lm[0] in "LR" and lm[1:] in STYLE_WORDS:
            side, rest = lm[0], STYLE_WORDS[lm[1:]]
        elif lm is not None and lm in STYLE_WORDS:
            side, rest = "", STYLE_WORDS[lm]
        elif len(ws) > 1 and ws[0] in ("l", "r"):
            side, rest = ws[0].upper(), ws[1:]
        else:
            out.append(n)
            continue
        out.append(style(side, [w.capitalize() for w in rest]))
    return tuple(out)


# a landmark's words in the fuzz: names the vocabulary knows, as other labs write them
STYLE_WORDS = {
    "ASI": ["asis"],
    "PSI": ["psis"],
    "SACR": ["sacrum"],
    "KNE": ["knee"],
    "KNM": ["knee", "med"],
    "ANK": ["ankle"],
    "MED": ["ankle", "medial"],
    "HEE": ["heel"],
    "TOE": ["toe", "tip"],
    "MT5": ["met5"],
    "THI": ["thigh"],
    "TIB": ["tibia"],
    "SHO": ["acromion"],
    "ELB": ["elbow"],
    "ELM": ["elbow", "med"],
    "WRA": ["wrist", "radial"],
    "WRB": ["wrist", "ulnar"],
    "FHD": ["forehead"],
    "BHD": ["back", "head"],
    "C7": ["c7"],
    "CLAV": ["jugular", "notch"],
    "STRN": ["sternum"],
    "T10": ["t10"],
}
SIDE_WORD = {"L": "Left", "R": "Right", "": ""}
STYLES = {
    "dots": lambda s, ws: ".".join(([s] if s else []) + ws),
    "underscores_lower": lambda s, ws: "_".join(([s.lower()] if s else []) + [w.lower() for w in ws]),
    "camel": lambda s, ws: SIDE_WORD[s] + "".join(ws),
    "side_last": lambda s, ws: "_".join(ws + ([s] if s else [])),
    "prefixed_dashes": lambda s, ws: "Sub01:" + "-".join(([SIDE_WORD[s]] if s else []) + ws),
}
FUZZ_FILES = (
    ("pycgm_sample/pyCGM_Test_walk.c3d", None),
    ("btk_pig/BELT_C_walk.c3d", None),
    ("opensim/rajagopal_motion_capture_walk.trc", "opensim/rajagopal_static_walk_1.trc"),
    ("hamner2010/Hamner_subject02_running.trc", "hamner2010/Hamner_subject02_static.trc"),
)


@pytest.mark.realdata
@pytest.mark.parametrize("trial,static", FUZZ_FILES)
def test_label_styles_give_the_same_joints(data_root, trial, static):
    """The data's marker files with every label rewritten in each style: the same
    marker set, the same joints to the bit, the same missing ones."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BELT_C's parameters written twice
        mk = markers.unprefixed(markers.load_markers(data_root / "other" / trial))
        st = None if static is None else markers.unprefixed(markers.load_markers(data_root / "other" / static))
    base = marker_joints.solve_joints(mk, static=st)
    assert base.missing in ((), ("head",))
    changed = 0
    for name, style in STYLES.items():
        renamed = mk._replace(names=_rename(mk.names, style))
        changed += sum(a != b for a, b in zip(renamed.names, mk.names, strict=True))
        st2 = None if st is None else st._replace(names=_rename(st.names, style))
        got = marker_joints.solve_joints(renamed, static=st2)
        assert got.markerset == base.markerset, name
        assert got.missing == base.missing, name
        np.testing.assert_array_equal(got.joints, base.joints, err_msg=name)
        # info says which label each landmark was read from
        assert any(f"({label})" in how for how in got.methods.values() for label in got.labels.values())
    assert changed >= 4 * 20, changed  # (Hamner's labels are written with dots already)


def test_two_labels_of_one_landmark_are_not_guessed_between():
    """A set name two labels could each be is left unread, with a warning, when neither
    is spelt as the set spells it."""
    ms = marker_set.load_markerset("plugin_gait")
    mk = markers.Markers(np.zeros((2, 3, 3)), ("L.Knee", "LeftKnee", "Matt:LANK"), 100.0, "m", "t.trc")
    with pytest.warns(UserWarning, match=r"L\.Knee, LeftKnee could each be LKNE"):
        out, labels = marker_set.in_set_names(mk, ms)
    assert labels == {"LANK": "Matt:LANK"}
    assert out.names == ("L.Knee", "LeftKnee", "LANK")


def test_cluster_words_take_the_sides_numbered_and_named_markers():
    ms = marker_set.load_markerset("anatomical")
    names = ("R.Shank.Upper", "r_sh2", "RTB1", "RSHN", "R_Shoulder", "RSHO", "L.Shank.Front", "RKNE", "RTIBX")
    assert marker_set.cluster_markers(ms, "r_shank", names) == ("RKNE", "R.Shank.Upper", "r_sh2", "RTB1", "RSHN")


def _lower_leg_only(ms, keep):
    """The marker set with its knee and ankle ways cut to those ``keep`` accepts."""
    joints = dict(ms.joints)
    for j in ("l_knee", "r_knee", "l_heel", "r_heel"):
        joints[j] = tuple(w for w in ms.joints[j] if keep(w))
    return ms._replace(joints=joints)


@pytest.mark.realdata
def test_estimated_widths_against_vicons_joint_centres(data_root):
    """Without the subject's knee and ankle widths: the chord function with widths
    estimated from the shank, and the lateral markers alone moved medially by the
    estimate, against Vicon's own knee and ankle centres (FEO, TIO; mean over frames,
    mm).  BELT_C's widths are near the estimate, pyCGM's knee (144 mm measured against
    111 estimated) is not: that is the estimate's spread across people."""
    pig = marker_set.load_markerset("plugin_gait")
    bound = {  # file -> (chord, lateral) bound, mm: measured 4.1-5.5 / 6-21, 9-23 / 16-53
        "btk_pig/BELT_C_walk.c3d": (6.5, 23.0),
        "pycgm_sample/pyCGM_Test_walk.c3d": (25.0, 55.0),
    }
    for name, (chord_mm, lateral_mm) in bound.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mk = markers.unprefixed(markers.read_c3d(data_root / "other" / name))
        bare = mk._replace(params={k: v for k, v in mk.params.items() if not k.endswith("WIDTH")})
        for keep, limit in (
            (lambda w: "estimate" in w, chord_mm),
            (lambda w: "lateral" in w, lateral_mm),
        ):
            res = marker_joints.solve_joints(bare, _lower_leg_only(pig, keep))
            assert "estimated: the centre" in res.methods["l_knee"]
            for joint, tag in (("knee", "FEO"), ("heel", "TIO")):
                for s in "LR":
                    vicon = conventions.to_y_up(mk.positions[:, mk.names.index(f"{s}{tag}")], res.up)
                    err = np.linalg.norm(res.joints[:, body.JOINT_INDEX[f"{s.lower()}_{joint}"]] - vicon, axis=-1)
                    assert np.nanmean(err) * 1000 < limit, (name, joint, s, np.nanmean(err) * 1000)


MEDIAL_FILES = (
    "hamner2010/Hamner_subject02_static.trc",
    "opensim/rajagopal_static_walk_1.trc",
    "rajagopal2016/Rajagopal_static_run.trc",
    "opensim_core/Treadmill_walking2.c3d",
    "addbiomechanics/Expert1_static1.trc",
    "addbiomechanics/harvester_ex1_treadmill_walk.trc",
)


@pytest.mark.realdata
def test_lateral_markers_alone_against_the_medial_midpoint(data_root):
    """Six people with lateral and medial knee and ankle markers: the knee and ankle
    from the lateral marker alone (the estimated width, the pelvis's right-left axis)
    against the midpoint of the two.  Measured 4-31 mm, mean 14 mm."""
    anat = marker_set.load_markerset("anatomical")
    errs = []
    for name in MEDIAL_FILES:
        mk = markers.load_markers(data_root / "other" / name)
        ref = marker_joints.solve_joints(mk, _lower_leg_only(anat, lambda w: "midpoint" in w))
        est = marker_joints.solve_joints(mk, _lower_leg_only(anat, lambda w: "lateral" in w))
        for j in ("l_knee", "r_knee", "l_heel", "r_heel"):
            k = body.JOINT_INDEX[j]
            assert ref.methods[j].startswith("midpoint") and "alone" in est.methods[j]
            errs.append(np.nanmean(np.linalg.norm(ref.joints[:, k] - est.joints[:, k], axis=-1)) * 1000)
    assert max(errs) < 32.0 and np.mean(errs) < 15.0, errs


# files whose left and right legs differ by over 5 %, and why: "markers" (the lateral
# knee-ankle marker distances differ alike), "wands" (sample04 was calibrated with a knee
# alignment device: without its static trial's thigh rotation the chord's plane is off,
# and the lateral markers alone give even legs)
ASYMMETRIC = {
    "c3d_org/sample04_Matt_walk.c3d": "wands",
    "c3d_org/sample09_42798_walk.c3d": "markers",
    "c3d_org/sample10_unknown_walk.c3d": "markers",
}
# what a lab's lower-body or leg-only marker set may lack
UPPER = {"head", "neck", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist"}


def _motion_files(root):
    return sorted(p for p in (root / "other").rglob("*") if p.suffix.lower() in mocap.MOTION_TYPES)


@pytest.mark.realdata
def test_every_motion_file_of_the_data_gives_its_joints(data_root):
    """Every motion file under other/ (70): read, with each joint found or named
    missing with what it lacks (only the head and arms of sets without their markers),
    and plausible legs (thigh and shank 0.3-0.55 m, left and right within 5 %)."""
    files = _motion_files(data_root)
    assert len(files) >= 70
    J = body.JOINT_INDEX
    for p in files:
        rel = p.relative_to(data_root / "other").as_posix()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pr = mocap.probe(p)
        x = pr.motion.joints
        for j in pr.missing:
            assert np.isnan(x[:, J[j]]).all(), (rel, j)
            said = r"missing \((.*lacks |no way in the marker set)"
            assert j in ("pelvis", "neck") or re.match(said, pr.methods[j]), (rel, j, pr.methods[j])
        assert set(pr.missing) <= {
            "head",
            "neck",
            "l_shoulder",
            "r_shoulder",
            "l_elbow",
            "r_elbow",
            "l_wrist",
            "r_wrist",
        }
        seg = {}
        for s in "lr":
            seg[s + "thigh"] = np.nanmedian(np.linalg.norm(x[:, J[s + "_hip"]] - x[:, J[s + "_knee"]], axis=-1))
            seg[s + "shank"] = np.nanmedian(np.linalg.norm(x[:, J[s + "_knee"]] - x[:, J[s + "_heel"]], axis=-1))
        assert all(0.3 <= v <= 0.55 for v in seg.values()), (rel, seg)
        if rel not in ASYMMETRIC:
            for part in ("thigh", "shank"):
                a, b = seg["l" + part], seg["r" + part]
                assert abs(a - b) / max(a, b) < 0.05, (rel, part, a, b)


@pytest.mark.realdata
@pytest.mark.parametrize("rel", sorted(ASYMMETRIC))
def test_asymmetric_legs_are_explained(data_root, rel):
    """Where the joints' shanks differ by over 5 % left to right: the lateral knee and
    ankle markers' own distances differ the same way (within 3 points), or, for the
    wands' fault, the lateral markers alone give shanks within 5 %."""

    def shanks(x):
        J = body.JOINT_INDEX
        return [np.nanmedian(np.linalg.norm(x[:, J[s + "_knee"]] - x[:, J[s + "_heel"]], axis=-1)) for s in "lr"]

    pig = marker_set.load_markerset("plugin_gait")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mk = markers.load_markers(data_root / "other" / rel)
        shank = shanks(mocap.probe(data_root / "other" / rel).motion.joints)
        lateral = shanks(marker_joints.solve_joints(mk, _lower_leg_only(pig, lambda w: "lateral" in w)).joints)
    assert abs(shank[0] - shank[1]) / max(shank) > 0.05
    if ASYMMETRIC[rel] == "wands":
        assert abs(lateral[0] - lateral[1]) / max(lateral) < 0.05, lateral
        return
    named = marker_set.in_set_names(mk, pig)[0]
    pos = {n: named.positions[:, i] for i, n in enumerate(named.names)}
    mark = [np.nanmedian(np.linalg.norm(pos[s + "KNE"] - pos[s + "ANK"], axis=-1)) for s in "LR"]
    assert abs(shank[0] / shank[1] - mark[0] / mark[1]) < 0.03, (shank, mark)


@pytest.mark.realdata
def test_marker_joints_against_the_skeleton_of_the_same_take(data_root):
    """HDM05's dg run exists as C3D markers and as its AMC skeleton: after one rigid
    alignment of the two labs' frames (a quarter turn about the vertical), the joints
    the markers give lie where the skeleton's are up to the two conventions' offsets
    (the hips within 30 mm, every joint within 80 mm, mean over frames)."""
    a = mocap.probe(data_root / "other" / "hdm05" / "HDM_dg_06-03_03_120.c3d").motion.joints
    b = mocap.probe(data_root / "other" / "hdm05" / "HDM_dg_06-03_03_120.amc").motion.joints
    assert a.shape == b.shape and np.isfinite(a).all() and np.isfinite(b).all()
    X, Y = b.reshape(-1, 3), a.reshape(-1, 3)
    mx, my = X.mean(0), Y.mean(0)
    U, _, Vt = np.linalg.svd((X - mx).T @ (Y - my))
    R = (U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt).T
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(90.0, abs=1.0)
    err = np.linalg.norm(a - ((b - mx) @ R.T + my), axis=-1).mean(axis=0) * 1000
    J = body.JOINT_INDEX
    assert err[J["l_hip"]] < 30 and err[J["r_hip"]] < 30 and err.max() < 80, np.round(err)


def test_a_lateral_marker_moves_towards_the_midline():
    """`joint_centres.lateral_joint` by hand: left at +z, the shank vertical, the left knee
    marker 0.14 m out moves 0.05 m in (−z), the right one out at −0.14 m moves +z; a
    tilted shank keeps the move perpendicular to it."""
    from aspace_jax.io.mocap import joint_centres

    right, left = np.array([[0.0, 1.0, -0.12]]), np.array([[0.0, 1.0, 0.12]])
    knee_l, ankle_l = np.array([[0.0, 0.5, 0.14]]), np.array([[0.0, 0.1, 0.14]])
    got = joint_centres.lateral_joint(knee_l, right, left, knee_l, ankle_l, 0.05, "left")
    np.testing.assert_allclose(got, [[0.0, 0.5, 0.09]], atol=1e-12)
    knee_r, ankle_r = knee_l * [1, 1, -1], ankle_l * [1, 1, -1]
    got = joint_centres.lateral_joint(knee_r, right, left, knee_r, ankle_r, 0.05, "right")
    np.testing.assert_allclose(got, [[0.0, 0.5, -0.09]], atol=1e-12)
    tilted = np.array([[0.0, 0.1, 0.14 + 0.4 * np.tan(0.2)]])  # the shank leaning 0.2 rad outwards
    got = joint_centres.lateral_joint(knee_l, right, left, knee_l, tilted, 0.05, "left")
    axis = (tilted - knee_l) / np.linalg.norm(tilted - knee_l)
    move = got - knee_l
    assert abs(float(np.sum(move * axis))) < 1e-12 and np.linalg.norm(move) == pytest.approx(0.05)
    assert move[0, 2] < 0


@pytest.mark.realdata
def test_a_set_that_estimates_joints_loses_to_one_that_measures_them(data_root):
    """pyCGM's Plug-in Gait walk with a top-of-head marker added: `anatomical` would find
    one joint more (the head at that marker) but estimate the knees and ankles that
    Plug-in Gait finds from the subject's widths; Plug-in Gait is chosen."""
    mk = markers.unprefixed(markers.read_c3d(data_root / "other" / "pycgm_sample" / "pyCGM_Test_walk.c3d"))
    head = mk.positions[:, mk.names.index("LFHD")] + [0.0, 0.0, 0.1]
    more = mk._replace(positions=np.concatenate([mk.positions, head[:, None]], axis=1), names=(*mk.names, "HEAD"))
    assert marker_joints.choose_markerset(more, static=False).name == "plugin_gait"
    res = marker_joints.solve_joints(more)
    knee = res.methods["l_knee"]
    assert res.markerset == "plugin_gait" and knee.startswith("chord") and "estimated" not in knee
