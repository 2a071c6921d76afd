"""Ground truth with missing joints (a marker set without head markers) and at another
frame rate than the model: tracking never observes nor scores a missing joint, takes
the lengths it lacks from the model, resamples the sequence to the model's rate;
training leaves out the cycles in which a joint is missing.  Complete data at the
model's rate takes exactly the path it always took."""

import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.cli import main
from aspace_jax.core import aspace, body
from aspace_jax.core import metrics as evaluate
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.datasets import synthetic
from aspace_jax.evaluation.protocol import at_model_rate, track_test_sequence
from aspace_jax.io import mocap
from aspace_jax.prior import from_motions, model_file, training
from aspace_jax.tracker import TrackerConfig, TrackerParams, sequence

D = 10
OPENSIM = ("other", "opensim", "rajagopal_motion_capture_walk.trc")


# ----------------------------------------------------------------------------- NumPy references


def _error_ref(est, gt):
    """eq. 6.1 over the joints whose ground truth is finite, by loops.  (R,T,15,3), (T,15,3) -> (R,T)."""
    R, T = est.shape[:2]
    out = np.full((R, T), np.nan)
    for r in range(R):
        for t in range(T):
            d = [np.linalg.norm(est[r, t, j] - gt[t, j]) for j in range(15) if np.isfinite(gt[t, j]).all()]
            if d:
                out[r, t] = 1000.0 * sum(d) / len(d)
    return out


def _lengths_ref(gt, model_lengths):
    """Limb lengths by loops: the mean over the frames with both joints; a limb never
    present: the model's, times Σ person / Σ model over the limbs present."""
    have, L = {}, np.full(12, np.nan)
    for l, (_, a, b) in enumerate(body.LIMBS):
        n = [
            np.linalg.norm(gt[t, b] - gt[t, a])
            for t in range(len(gt))
            if np.isfinite(gt[t, a]).all() and np.isfinite(gt[t, b]).all()
        ]
        if n:
            L[l], have[l] = sum(n) / len(n), True
    scale = sum(L[l] for l in have) / sum(model_lengths[l] for l in have)
    return np.array([L[l] if l in have else scale * model_lengths[l] for l in range(12)])


def test_joint_error_mm_skips_missing_ground_truth():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(6, 15, 3))
    est = gt[None] + 0.01 * rng.normal(size=(2, 6, 15, 3))
    # complete: the plain mean over 15 joints, to the bit
    plain = 1000.0 * jnp.mean(jnp.linalg.norm(jnp.asarray(est) - gt, axis=-1), axis=-1)
    assert np.array_equal(np.asarray(evaluate.joint_error_mm(est, gt)), np.asarray(plain))
    gt[:, body.HEAD] = np.nan  # never given
    gt[2, body.L_WRIST] = np.nan  # lost in one frame
    gt[4] = np.nan  # nothing in one frame
    got = np.asarray(evaluate.joint_error_mm(est, gt))
    np.testing.assert_allclose(got, _error_ref(est, gt), rtol=1e-12)
    assert np.isnan(got[:, 4]).all() and np.isfinite(np.delete(got, 4, axis=1)).all()
    # a tracker that fails (NaN estimate) is not hidden by the mask
    est[0, 1, body.PELVIS] = np.nan
    assert np.isnan(np.asarray(evaluate.joint_error_mm(est, gt))[0, 1])
    assert evaluate.scored_joints(gt).tolist() == [j != body.HEAD for j in range(15)]


def test_person_lengths_reference():
    walk = synthetic.walker(seed=1, n_subjects=1, n_cycles=2)[0].joints[:40]
    model_lengths = np.asarray(body.limb_lengths(walk)) * 1.1 + 0.01 * np.arange(12)
    np.testing.assert_allclose(sequence.person_lengths(walk, model_lengths), body.limb_lengths(walk), rtol=1e-12)
    gt = walk.copy()
    gt[:, body.HEAD] = np.nan  # the neck limb never present: the model's, scaled
    gt[5:9, body.L_KNEE] = np.nan  # thigh and leg present in the other frames
    got = sequence.person_lengths(gt, model_lengths)
    np.testing.assert_allclose(got, _lengths_ref(gt, model_lengths), rtol=1e-12)
    assert got[body.LIMB_INDEX["neck"]] != pytest.approx(np.asarray(body.limb_lengths(walk))[3])
    with pytest.raises(ValueError, match="neck missing in every frame and the model has no limb lengths"):
        sequence.person_lengths(gt, None)


def test_partial_project_is_eq_4_8_on_the_components_present():
    walk = synthetic.walker(seed=2, n_subjects=1, n_cycles=2)[0].joints
    space = aspace.fit(np.asarray(body.directions(walk)), b=5)
    x = np.random.default_rng(3).normal(size=(4, 5)) * np.sqrt(np.asarray(space.eigvals))
    psi = np.array(aspace.unproject(space, x))  # in the aSpace's span: recoverable
    np.testing.assert_allclose(sequence.partial_project(space, psi), aspace.project(space, psi), atol=1e-12)
    psi[:, 9:12] = np.nan  # the neck limb
    np.testing.assert_allclose(sequence.partial_project(space, psi), x, atol=1e-10)


# ----------------------------------------------------------------------------- tracking


# ----------------------------------------------------------------------------- on CMU data


@pytest.fixture(scope="module")
def cmu(data_root):
    """A walking model from two training trials and the first 120 frames of S1.  Every
    tracking below, the CLI's of the OpenSim walk included, is the PFT with N = 64 and 2
    runs on 97-128 tracked frames, which the tracker pads to 128: one compilation."""
    cyc = datasets.motion_cycles(["16_15", "16_21"], data_root)
    model, _ = from_motions.learn_from_motions(cyc.joints, b=5, d=D)
    seq = datasets.test_sequence("S1", data_root)
    return model, seq._replace(joints=seq.joints[:120])


@pytest.mark.realdata
def test_protocol_never_observes_a_missing_joint(cmu):
    model, seq = cmu
    gt = seq.joints.copy()
    gt[:, body.HEAD] = np.nan
    for unlabeled in (False, True):
        cfg = TrackerConfig.defaults("pft", n_particles=16, d=D, unlabeled=unlabeled)
        p = sequence.protocol(jax.random.key(0), model, gt, "lateral", body.JOINT_SETS["3"], cfg, None, 2)
        mask = np.asarray(p.observations.mask)
        col = 0 if unlabeled else body.HEAD  # unlabeled: the points of the joint set, head first
        assert not mask[:, col].any() and mask.sum() == 2 * (len(gt) - D)
        assert np.isfinite(np.asarray(p.initial_postures)).all() and np.isfinite(np.asarray(p.contexts.lengths)).all()
    gt[3, body.PELVIS] = np.nan
    with pytest.raises(ValueError, match="pelvis is missing in 1 frame"):
        sequence.protocol(jax.random.key(0), model, gt, "lateral", None, cfg, None, 2)


@pytest.mark.realdata
def test_test_sequence_at_the_model_rate(cmu):
    """A sequence at 100 fps is resampled to the model's 120 (linear, NaN stays NaN) and
    the row says so; one at the model's rate is left as it is."""
    model, s1 = cmu
    j100 = s1.joints[:100].copy()  # relabelled 100 fps: 100 frames give ⌊99·1.2⌋ + 1 = 119 at 120
    j100[:, body.HEAD] = np.nan
    seq = s1._replace(joints=j100, fps=100.0)
    at = at_model_rate(model, seq)
    assert (at.fps, at.resampled_from_fps, len(at.joints)) == (120.0, 100.0, 119)
    t = np.arange(119) / 1.2  # input frame of each output frame
    i0 = np.minimum(np.floor(t).astype(int), 98)
    w = (t - i0)[:, None, None]
    np.testing.assert_allclose(at.joints, (1 - w) * j100[i0] + w * j100[i0 + 1], rtol=1e-12)
    assert np.isnan(at.joints[:, body.HEAD]).all() and np.isfinite(np.delete(at.joints, body.HEAD, axis=1)).all()
    assert at_model_rate(model, at) is at and at_model_rate(model, s1) is s1
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D)
    row = track_test_sequence(model, seq, "lateral", "all", cfg, TrackerParams.defaults(), runs=2).row
    assert row["resampled_from_fps"] == 100.0 and row["frames"] == 119 - D
    assert row["joints_missing"] == ["head"] and len(row["joints_scored"]) == 14 and np.isfinite(row["mean_mm"])


def _per_joint_mm(res, gt):
    """(R,T',15) distances of the runs' estimates to the ground truth, mm."""
    return 1000.0 * np.linalg.norm(res.joints - np.asarray(gt)[res.frames][None], axis=-1)


@pytest.mark.realdata
def test_missing_joint_is_an_unobserved_one(cmu):
    """r_wrist missing in the tracked frames (present in the first d, which start the
    tracker) tracks exactly as r_wrist not observed: with the 3-joint set (which does
    not observe it) and with all joints against the comma list of the 14 others.  The
    error is the complete run's restricted to the 14 joints scored."""
    model, seq = cmu
    hidden = seq.joints.copy()
    hidden[D:, body.R_WRIST] = np.nan
    others = [j for j in range(15) if j != body.R_WRIST]
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D)
    params = TrackerParams.defaults()
    for joints, unobserved in (("3", "3"), ("all", ",".join(body.JOINTS[j] for j in others))):
        full = track_test_sequence(model, seq, "lateral", unobserved, cfg, params, seed=2, runs=2)
        miss = track_test_sequence(model, seq._replace(joints=hidden), "lateral", joints, cfg, params, seed=2, runs=2)
        np.testing.assert_allclose(
            miss.result.joints[..., others, :], full.result.joints[..., others, :], rtol=0, atol=1e-9
        )
        want = _per_joint_mm(full.result, seq.joints)[..., others].mean(axis=-1)
        np.testing.assert_allclose(miss.result.errors, want, rtol=1e-9)
        assert miss.row["mean_mm"] == pytest.approx(want.mean(axis=1).mean(), rel=1e-9)
        assert miss.row["joints_missing"] == ["r_wrist"] and miss.row["joints_scored"] == [
            body.JOINTS[j] for j in others
        ]
        assert "joints_missing" not in full.row  # complete data: the row it always had


@pytest.mark.realdata
def test_joint_missing_everywhere(cmu):
    """r_wrist missing in every frame: its limb takes the model's length, scaled; the
    first postures come from the 11 limbs present, so the runs differ a little from the
    complete ones, and the error is over the 14 joints scored (measured over the 110
    tracked frames, seeds 2-4: −0.5, 2.1 and −0.3 mm from the complete runs')."""
    model, seq = cmu
    hidden = seq.joints.copy()
    hidden[:, body.R_WRIST] = np.nan
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D)
    params = TrackerParams.defaults()
    p = sequence.protocol(jax.random.key(0), model, hidden, "lateral", None, cfg, params, 2)
    L, Lm = np.asarray(body.limb_lengths(seq.joints)), np.asarray(model.lengths)
    have = np.arange(12) != body.LIMB_INDEX["r_forearm"]
    np.testing.assert_allclose(
        np.asarray(p.contexts.lengths[0]), np.where(have, L, Lm * L[have].sum() / Lm[have].sum()), rtol=1e-9
    )
    assert not np.asarray(p.observations.mask)[:, body.R_WRIST].any()
    full = track_test_sequence(model, seq, "lateral", "3", cfg, params, seed=2, runs=2)
    miss = track_test_sequence(model, seq._replace(joints=hidden), "lateral", "3", cfg, params, seed=2, runs=2)
    assert miss.row["joints_missing"] == ["r_wrist"] and np.isfinite(miss.result.errors).all()
    others = [j for j in range(15) if j != body.R_WRIST]
    want = _per_joint_mm(full.result, seq.joints)[..., others].mean()
    assert miss.row["mean_mm"] == pytest.approx(want, abs=3.0)


@pytest.fixture(scope="module")
def opensim_walk(data_root):
    path = data_root.joinpath(*OPENSIM)
    if not path.is_file():
        pytest.skip("OpenSim walk not in the data folder")
    return path


@pytest.mark.realdata
@pytest.mark.slow
def test_cli_tracks_the_opensim_walk(cmu, opensim_walk, tmp_path, capsys):
    """`track --test <the OpenSim .trc>` with a CMU model: one cycle at 100 Hz resampled
    to 120, the head (no markers) neither observed nor scored.  The tracker of the tests
    above (N = 64, 2 runs, 126 tracked frames padded to their 128)."""
    model, _ = cmu
    path = tmp_path / "walk.npz"
    model_file.save(model, path)
    capsys.readouterr()
    assert (
        main(["track", "--model", str(path), "--test", str(opensim_walk), "--particles", "64", "--runs", "2", "--json"])
        == 0
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["joints_missing"] == ["head"] and len(out["joints_scored"]) == 14
    assert out["resampled_from_fps"] == 100.0 and out["frames"] == 136 - D  # 114 frames at 100 Hz, ⌊113·1.2⌋ + 1 at 120
    assert 0 < out["mean_mm"] < 200
    assert main(["track", "--model", str(path), "--test", str(opensim_walk), "--units", "cm"]) == 2
    assert "units= do(es) not apply to .trc files" in capsys.readouterr().err


# ----------------------------------------------------------------------------- training


def test_training_skips_cycles_with_a_missing_joint():
    walkers = synthetic.walker(seed=0, n_subjects=2, n_cycles=3)
    cut = datasets.motion_cycles(walkers)
    lost = walkers[1]
    j = lost.joints.copy()
    a, b = mocap.cycles(lost)[1]
    j[a + 5, body.L_WRIST] = np.nan  # one frame of its second cycle
    motions = [walkers[0], lost._replace(joints=j)]
    model, summary = training.train_report(files=motions)
    assert summary["cycles"] == len(cut.joints) - 1 and summary["fps"] == 120.0
    assert summary["skipped"] == [
        f"{lost.name}: 1 cycle(s) skipped (frames {a}-{b}): joint(s) l_wrist missing in "
        "them (an aSpace takes no posture with a missing joint)"
    ]
    assert float(model.fps) == 120.0 and np.isfinite(np.asarray(model.mean)).all()
    j[:, body.HEAD] = np.nan
    w0 = walkers[0].joints.copy()
    w0[:, body.HEAD] = np.nan
    with pytest.raises(
        ValueError,
        match=re.escape(f"{walkers[0].name}, {lost.name}: 0 complete cycle(s)") + ".*joint\\(s\\) head missing",
    ):
        training.train_report(files=[walkers[0]._replace(joints=w0), lost._replace(joints=j)])
    # a motion too short for a cycle is named among those left out, not dropped silently
    short = walkers[0]._replace(joints=walkers[0].joints[:20], name="short")
    model, summary = training.train_report(files=[walkers[0], short])
    assert summary["skipped"] == ["short: no complete gait cycle in it (too short, or no heel strikes found)"]


def _pair_trc(path, joints, rate, skip=(), hide=None):
    """A TRC of two markers 5 cm either side of every joint but the pelvis and neck
    (which the marker set takes as midpoints of the hips and shoulders), mm; hide:
    (marker, frames) left empty."""
    names, pos = [], []
    for j in body.JOINTS:
        if j in ("pelvis", "neck") or j in skip:
            continue
        for sign, tag in ((1, "a"), (-1, "b")):
            names.append(f"{j}.{tag}")
            pos.append(1000.0 * (joints[:, body.JOINT_INDEX[j]] + sign * np.array([0.05, 0.0, 0.0])))
    pos = np.stack(pos, axis=1)
    if hide is not None:
        pos[hide[1], names.index(hide[0])] = np.nan
    lines = [
        "PathFileType\t4\t(X/Y/Z)\t" + path.name,
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{len(pos)}\t{len(names)}\tmm\t{rate:g}\t1\t{len(pos)}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(len(names))),
        "",
    ]
    for t, row in enumerate(pos):
        cells = [str(t + 1), f"{t / rate:.5f}"]
        for m in row:
            cells += ["", "", ""] if np.isnan(m).any() else [f"{v:.6f}" for v in m]
        lines.append("\t".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_train_cli_on_marker_files_names_what_it_leaves_out(tmp_path, capsys):
    """`train FILE… --markerset`: a wrist marker hidden for 10 frames loses its joint there,
    and the cycle holding them is left out with a warning naming the file and the joint
    (a wrist: a hole in a leg breaks the cycle detection, so no complete cycle holds it);
    files of 100 and 120 Hz train at 120; a file without head markers gives no cycle,
    so alone it is refused, naming it."""
    pairs = tmp_path / "pairs.toml"
    joints = [j for j in body.JOINTS if j not in ("pelvis", "neck")]
    pairs.write_text(
        'name = "pairs"\ndetect = ["l_hip.a"]\n'
        + "".join(f'[[joints.{j}]]\nmidpoint = ["{j}.a", "{j}.b"]\n' for j in joints)
    )
    slow = synthetic.walker(seed=0, n_subjects=1, n_cycles=3, fps=100.0)[0]
    # another subject of the same seed: the 5 cycles trained here and their longest (127
    # frames) are those `test_training_skips_cycles_with_a_missing_joint` trains, one
    # compilation of the synchronisation for both
    fast = synthetic.walker(seed=0, n_subjects=2, n_cycles=3, fps=120.0)[1]
    a, b = mocap.cycles(slow)[1]
    holed = _pair_trc(tmp_path / "holed.trc", slow.joints, 100.0, hide=("l_wrist.a", slice(a + 3, a + 13)))
    whole = _pair_trc(tmp_path / "whole.trc", fast.joints, 120.0)
    capsys.readouterr()
    assert (
        main(["train", str(holed), str(whole), "--markerset", str(pairs), "-o", str(tmp_path / "m.npz"), "--json"]) == 0
    )
    cap = capsys.readouterr()
    out = json.loads(cap.out.strip().splitlines()[-1])
    assert out["source"] == "files" and out["fps"] == 120.0 and out["trials"] == ["holed", "whole"]
    assert len(out["skipped"]) == 1 and out["skipped"][0].startswith("holed: 1 cycle(s) skipped (frames ")
    assert "warning: cycle(s) left out of training: holed: 1 cycle(s)" in cap.err and "l_wrist missing" in cap.err
    assert float(model_file.load(tmp_path / "m.npz").fps) == 120.0
    headless = _pair_trc(tmp_path / "headless.trc", slow.joints, 100.0, skip=("head",))
    assert main(["train", str(headless), "--markerset", str(pairs), "-o", str(tmp_path / "n.npz")]) == 2
    err = capsys.readouterr().err
    assert f"{headless}: 0 complete cycle(s)" in err and "joint(s) head missing" in err
    assert not (tmp_path / "n.npz").exists()
    assert main(["train", str(tmp_path / "a.bvh"), "--markerset", "plugin_gait", "-o", str(tmp_path / "n.npz")]) == 2
    assert "--markerset: applies to .c3d, .trc files" in capsys.readouterr().err
    assert main(["train", "--units", "cm", "-o", str(tmp_path / "n.npz")]) == 2
    assert "--units: read motion files" in capsys.readouterr().err


def test_motion_names_list_the_marker_files():
    with pytest.raises(ValueError, match=re.escape("expected a motion file (.amc, .bvh, .trc, .c3d)")):
        datasets.motion_path("not-a-trial")
    with pytest.raises(ValueError, match="markerset=: apply to a motion file"):
        datasets.test_sequence("S1", options={"markerset": "plugin_gait"})
