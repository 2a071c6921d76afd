"""End-to-end checks of the ``aspace-jax`` subcommands the lead owns (sync, track, demo),
the options every subcommand shares, and the layering (experiments never import the CLI)."""

import argparse
import ast
import contextlib
import io
import json
import re
import subprocess
import sys
import types
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.cli import as_flags, build_parser, main

REPO = Path(__file__).resolve().parents[2]
COMMANDS = {
    "info",
    "aspace",
    "sync",
    "train",
    "gait-id",
    "gait",
    "view",
    "detect",
    "track",
    "recognise",
    "fit-params",
    "experiment",
    "report",
    "demo",
}
#: the --json keys of `aspace-jax track` (with --refine also refine_steps and refined_*_mm)
TRACK_KEYS = {
    "sequence",
    "trial",
    "view",
    "joints",
    "tracker",
    "particles",
    "runs",
    "seed",
    "mean_mm",
    "max_mm",
    "min_mm",
    "std_mm",
    "estimate_std_mm",
    "draws_per_accept",
    "acceptance",
    "bound_hits",
    "bound_frames",
    "frames",
    "ms_per_frame",
    "compile_s",
    "rates",
    "misfit_frames",
    "misfit_reference_mm",
    "joints_scored",
    "joints_missing",
    "resampled_from_fps",
    "person",
}
REFINE_KEYS = {
    "refine_steps",
    "refined_mean_mm",
    "refined_max_mm",
    "refined_min_mm",
    "refined_std_mm",
    "refined_estimate_std_mm",
}
TRAIN_KEYS = {
    "action",
    "source",
    "trials",
    "cycles",
    "F",
    "b",
    "d",
    "explained",
    "pattern",
    "pattern_trial",
    "mean_sigma",
    "seconds",
    "output",
    "mirror",
}


def _last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_help_lists_every_command():
    text = build_parser().format_help()
    # the subcommand lines of the COMMAND group: four spaces, the name, then its help
    # (on the same line or, for a long name, indented further on the next)
    listed = {m.group(1) for m in re.finditer(r"^ {4}(\S+)", text, re.M)}
    assert listed == COMMANDS
    assert set(_subparsers()) == COMMANDS


def test_shared_options_declared_alike():
    for name, p in _subparsers().items():
        opts = {o: a for a in p._actions for o in a.option_strings}
        assert opts["--data"].metavar == "DIR" and opts["--data"].default is None, name
        if name != "report":
            assert opts["--json"].default is False, name
        if "--plot" in opts:
            assert opts["--plot"].metavar == "PNG" and opts["--plot"].default is None, name
        if "--output" in opts:
            # track writes a file only with --keypoints, which then requires -o (track_keypoints.check_args)
            assert opts["-o"] is opts["--output"] and opts["--output"].required == (name != "track"), name
    subs = _subparsers()
    assert {n for n, p in subs.items() if "--plot" in p.format_help()} == {
        "aspace",
        "sync",
        "train",
        "gait-id",
        "gait",
        "track",
        "recognise",
        "fit-params",
    }
    outs = {n: a.default for n, p in subs.items() for a in p._actions if "--out" in a.option_strings}
    assert outs == {"experiment": None, "report": "results", "demo": "results/demo"}
    # every command that writes a file can be told to overwrite it, the same way
    writes = {
        n
        for n, p in subs.items()
        if {"--plot", "--output", "--out"} & {o for a in p._actions for o in a.option_strings}
    }
    forced = {n for n, p in subs.items() for a in p._actions if "--force" in a.option_strings}
    assert forced == writes and "info" not in forced
    assert all(a.default is False for p in subs.values() for a in p._actions if "--force" in a.option_strings)


def test_experiments_never_import_the_cli():
    root = Path(__file__).resolve().parents[2] / "aspace_jax" / "experiments"
    for path in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            assert not any(n == "aspace_jax.cli" or n.startswith("aspace_jax.cli.") for n in names), path.name


@pytest.fixture(scope="module")
def synthetic_train(tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "walk.npz"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["train", "--synthetic", "--b", "5", "-o", str(out), "--json"]) == 0
    return out, json.loads(text.getvalue().strip().splitlines()[-1])


@pytest.fixture(scope="module")
def synthetic_model(synthetic_train):
    return synthetic_train[0]


def test_train_json(synthetic_train):
    path, summary = synthetic_train
    assert set(summary) == TRAIN_KEYS
    assert summary["source"] == "synthetic" and summary["output"] == str(path) and summary["b"] == 5
    assert summary["cycles"] == 32 and 0.5 < summary["explained"] <= 1.0


@pytest.mark.realdata
def test_train_on_a_cmu_trial_and_a_gait_lab_file(data_root, tmp_path, capsys):
    """One model from a CMU skeleton walk (120 Hz) and a Plug-in Gait C3D walk (100 Hz,
    marker joint centres): the lab file's cycles are resampled to the highest rate, its
    cycle with the head markers missing is left out and said so, and the two cycles of
    each file train."""
    from aspace_jax.prior import model_file

    out = tmp_path / "mix.npz"
    capsys.readouterr()
    lab = data_root / "other" / "btk_pig" / "BELT_C_walk.c3d"
    assert main(["train", "16_15", str(lab), "-o", str(out), "--json", "--data", str(data_root)]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["trials"] == ["16_15", "BELT_C_walk"] and summary["fps"] == 120.0
    assert summary["cycles"] == 4 and summary["source"] == "files"
    assert summary["skipped"] == [
        "BELT_C_walk: 1 cycle(s) skipped (frames 7-110): joint(s) head missing in them "
        "(an aSpace takes no posture with a missing joint)"
    ]
    assert "cycle(s) left out of training: BELT_C_walk" in captured.err
    model = model_file.load(out)
    assert float(model.fps) == 120.0 and np.isfinite(np.asarray(model.mean)).all()


def test_track_synthetic_json(synthetic_model, capsys):
    capsys.readouterr()
    assert (
        main(
            [
                "track",
                "--model",
                str(synthetic_model),
                "--test",
                "synthetic",
                "--cycles",
                "1",
                "--view",
                "frontal",
                "--joints",
                "3",
                "--particles",
                "64",
                "--runs",
                "3",
                "--json",
            ]
        )
        == 0
    )
    out = _last_json(capsys)
    assert set(out) == TRACK_KEYS
    for k in (
        "mean_mm",
        "max_mm",
        "min_mm",
        "std_mm",
        "estimate_std_mm",
        "draws_per_accept",
        "bound_hits",
        "frames",
        "ms_per_frame",
        "compile_s",
    ):
        assert np.isfinite(out[k]), k
    assert (out["sequence"], out["tracker"], out["particles"], out["runs"], out["seed"]) == (
        "synthetic",
        "pft",
        64,
        3,
        0,
    )
    assert out["min_mm"] <= out["mean_mm"] <= out["max_mm"]
    assert out["draws_per_accept"] >= 1.0 and 0.0 <= out["bound_hits"] <= out["bound_frames"] <= 1.0
    assert out["acceptance"] == out["draws_per_accept"]  # the old name, kept one release
    assert out["mean_mm"] < 80.0  # a tracked synthetic walk, not a lost one
    assert out["frames"] > 50


def test_track_params_file(synthetic_model, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker]\nbeta = 1.0\n")
    assert main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--params", str(bad)]) == 2
    assert "tracker.beta" in capsys.readouterr().err
    good = tmp_path / "p.toml"
    good.write_text("[tracker]\ngamma = 60.0\nk = 2.5\n")
    from aspace_jax.cli.track import load_params

    p = load_params(good)
    assert float(p.gamma) == 60.0 and float(p.k) == 2.5 and float(p.alpha) == 30.0
    neg = tmp_path / "neg.toml"
    neg.write_text("[tracker]\ngamma = -1.0\n")
    with pytest.raises(ValueError, match=r"tracker\.gamma' must be .*positive"):
        load_params(neg)
    # the file reaches the tracker: a much sharper likelihood changes the estimates (N = 64
    # and 3 runs, the programs test_track_synthetic_json compiled)
    sharp = tmp_path / "sharp.toml"
    sharp.write_text("[tracker]\ngamma = 2000.0\n")
    common = [
        "track",
        "--model",
        str(synthetic_model),
        "--test",
        "synthetic",
        "--cycles",
        "1",
        "--particles",
        "64",
        "--runs",
        "3",
        "--json",
    ]
    capsys.readouterr()
    assert main(common) == 0
    base = _last_json(capsys)
    assert main(common + ["--params", str(sharp)]) == 0
    tuned = _last_json(capsys)
    assert tuned["mean_mm"] != base["mean_mm"]


def test_track_user_errors(tmp_path, capsys):
    assert main(["track", "--model", str(tmp_path / "missing.npz"), "--test", "synthetic"]) == 2
    assert "missing.npz" in capsys.readouterr().err


def test_the_command_exits_2_with_one_line_across_the_process_boundary(tmp_path):
    """The command as a process (`python -m aspace_jax`, what the ``aspace-jax`` script
    runs): a user error is its exit status 2 and one line on stderr, no traceback.  The
    other tests call `aspace_jax.cli.main` in this process."""
    argv = [
        sys.executable,
        "-m",
        "aspace_jax",
        "track",
        "--model",
        str(tmp_path / "missing.npz"),
        "--test",
        "synthetic",
    ]
    r = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("aspace-jax track: error: ") and "missing.npz" in last, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


@pytest.mark.realdata
@pytest.mark.slow
def test_sync_cli_real_data(data_root, tmp_path, capsys):
    png = tmp_path / "sync.png"
    assert main(["sync", "--action", "walk", "--data", str(data_root), "--json", "--plot", str(png)]) == 0
    out = _last_json(capsys)
    assert png.stat().st_size > 10_000
    text = json.dumps(out)
    assert "pattern" in out
    # synchronisation must lower the distance to the pattern (see tests/prior/test_sync.py for the ratio)
    before = [v for k, v in out.items() if "before" in k and isinstance(v, (int, float))]
    after = [v for k, v in out.items() if "after" in k and isinstance(v, (int, float))]
    assert before and after and all(a < b for a, b in zip(after, before)), text


def test_track_sequence_rejects_inconsistent_input(synthetic_model):
    import jax

    from aspace_jax.datasets import catalogued as datasets
    from aspace_jax.prior import model_file
    from aspace_jax.tracker import TrackerConfig, TrackerParams, track_sequence

    model = model_file.load(synthetic_model)
    gt = datasets.test_sequence("synthetic", cycles=1).joints
    key = jax.random.PRNGKey(0)
    bad = gt.copy()
    bad[5, 3, 1] = np.nan  # a missing joint is NaN in all three coordinates (tests/test_missing_joints.py)
    with pytest.raises(ValueError, match="joints_gt: joint neck of frame 5 has a NaN coordinate"):
        track_sequence(key, model, bad, runs=1)
    bad[5, 3] = np.inf
    with pytest.raises(ValueError, match="joints_gt: contains inf"):
        track_sequence(key, model, bad, runs=1)
    bad = gt.copy()
    bad[7, 0] = np.nan
    with pytest.raises(ValueError, match="pelvis is missing in 1 frame"):
        track_sequence(key, model, bad, runs=1)
    with pytest.raises(ValueError, match="config.d"):
        track_sequence(key, model, gt, config=TrackerConfig.defaults("pft", d=8), runs=1)
    with pytest.raises(ValueError, match="config.b_filt"):
        track_sequence(key, model, gt, config=TrackerConfig.defaults("pft", b_filt=9), runs=1)
    with pytest.raises(ValueError, match="params.gamma"):
        track_sequence(key, model, gt, params=TrackerParams.defaults(gamma=-1.0), runs=1)


def test_track_refine_option(synthetic_model, capsys):
    capsys.readouterr()  # N = 64 and 3 runs: the filter is the program test_track_synthetic_json compiled
    assert (
        main(
            [
                "track",
                "--model",
                str(synthetic_model),
                "--test",
                "synthetic",
                "--cycles",
                "1",
                "--particles",
                "64",
                "--runs",
                "3",
                "--refine",
                "3",
                "--json",
            ]
        )
        == 0
    )
    out = _last_json(capsys)
    assert set(out) == TRACK_KEYS | REFINE_KEYS
    assert out["refine_steps"] == 3
    assert np.isfinite(out["refined_mean_mm"]) and out["refined_mean_mm"] != out["mean_mm"]
    assert abs(out["refined_mean_mm"] - out["mean_mm"]) < 0.5 * out["mean_mm"]
    assert main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--refine", "-1"]) == 2


def test_track_adapt_option(synthetic_model, capsys):
    """--adapt learns a subject offset online: the JSON says so, the offset is non-zero,
    the tracking still follows the walk; bad values exit 2."""
    capsys.readouterr()  # N = 64 and 3 runs: the misfit reference test_track_synthetic_json compiled
    assert (
        main(
            [
                "track",
                "--model",
                str(synthetic_model),
                "--test",
                "synthetic",
                "--cycles",
                "1",
                "--particles",
                "64",
                "--runs",
                "3",
                "--adapt",
                "5",
                "--json",
            ]
        )
        == 0
    )
    out = _last_json(capsys)
    assert set(out) == TRACK_KEYS | {"adapt_steps", "offset_norm"}
    assert out["adapt_steps"] == 5 and 0.0 < out["offset_norm"] < 1.0 and out["mean_mm"] < 80.0
    assert (
        main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--adapt", "3", "--adapt-prior", "0"])
        == 2
    )


def test_cli_and_experiments_track_through_one_function(synthetic_model, capsys):
    """`aspace-jax track --json` is `tracking.track_test_sequence`'s row plus trial, seed
    and timings; a second equal call compiles nothing and skips the timing pass.  (The
    tracker of test_track_synthetic_json, whose programs the file has compiled.)"""
    from aspace_jax.datasets import catalogued as datasets
    from aspace_jax.evaluation.protocol import track_test_sequence
    from aspace_jax.prior import model_file
    from aspace_jax.tracker import TrackerConfig, TrackerParams

    args = [
        "track",
        "--model",
        str(synthetic_model),
        "--test",
        "synthetic",
        "--cycles",
        "1",
        "--view",
        "frontal",
        "--joints",
        "3",
        "--particles",
        "64",
        "--runs",
        "3",
        "--seed",
        "3",
        "--json",
    ]
    capsys.readouterr()
    assert main(args) == 0
    cli = _last_json(capsys)
    model = model_file.load(synthetic_model)
    seq = datasets.test_sequence("synthetic", cycles=1)
    config = TrackerConfig.defaults("pft", n_particles=64, d=int(model.d))
    run = track_test_sequence(model, seq, "frontal", "3", config, TrackerParams.defaults(), seed=3, runs=3)
    # the row names the joints scored and a resampling only when there is something to
    # say (complete data at the model's rate here); the command always does
    assert set(cli) == set(run.row) | {
        "trial",
        "seed",
        "ms_per_frame",
        "compile_s",
        "rates",
        "misfit_frames",
        "misfit_reference_mm",
        "joints_scored",
        "joints_missing",
        "resampled_from_fps",
        "person",
    }
    assert (len(cli["joints_scored"]), cli["joints_missing"], cli["resampled_from_fps"]) == (15, [], None)
    for k, v in run.row.items():
        assert cli[k] == v, k  # the same key and program: the same numbers
    assert run.timing["compiled"] is False and run.timing["compile_s"] is None  # compiled by the CLI call
    assert run.timing["steady_s"] == run.timing["seconds"]
    assert run.result.errors.shape[0] == 3


@pytest.mark.parametrize("make", ["text", "toml_renamed", "truncated", "directory", "other_npz"])
def test_model_file_that_is_not_one_exits_2_naming_it(make, tmp_path, synthetic_train, capsys):
    """--model given something that is not a model: a clear message naming the file,
    exit 2, and numpy's pickle advice never shows."""
    path = tmp_path / "m.npz"
    if make == "text":
        path.write_text("hello\n")
    elif make == "toml_renamed":
        path.write_text("[tracker]\nalpha = 30.0\n")
    elif make == "truncated":
        good, _ = synthetic_train
        path.write_bytes(good.read_bytes()[:300])
    elif make == "directory":
        path.mkdir()
    else:
        np.savez(path, x=np.zeros(3))
    capsys.readouterr()
    assert main(["track", "--model", str(path), "--test", "synthetic", "--runs", "1"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "aspace_jax model file" in err and "pickle" not in err, err
    assert "Traceback" not in err


def test_json_output_is_strict(capsys):
    """print_json writes null for a non-finite number (NaN / Infinity are not JSON)."""
    import json

    from aspace_jax.cli._common import print_json

    print_json({"a": float("nan"), "b": [1.0, float("inf")], "c": np.float32(2.5), "d": jnp.asarray(3.0)})
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "NaN" not in line and "Infinity" not in line
    assert json.loads(line) == {"a": None, "b": [1.0, None], "c": 2.5, "d": 3.0}


def test_library_errors_become_flags_only_where_the_command_has_them():
    """The library names its arguments ("static: …", "static=FILE"); the command's error
    line names the option instead, and leaves alone a name it has no option for."""
    args = argparse.Namespace(static=None, joint_map=None, b=3)
    assert as_flags("b: must be >= 1, got 0", args) == "--b: must be >= 1, got 0"
    assert as_flags("x.trc: the static trial (static=FILE)", args) == "x.trc: the static trial (--static FILE)"
    assert as_flags("a map (joint_map=FILE.toml: …)", args) == "a map (--joint-map FILE.toml: …)"
    assert as_flags("d: too long; markerset=FILE.toml", args) == "d: too long; markerset=FILE.toml"


@pytest.mark.parametrize(
    "argv,named",
    [
        (["gait-id", "--synthetic", "--b", "0"], "--b: must be >= 1, got 0"),
        (["train", "--synthetic", "--d", "2", "-o", "{tmp}/m.npz"], "--d"),
        (["train", "--synthetic", "-o", "{tmp}/model_noext"], "model_noext.npz"),
        (["gait-id", "--synthetic", "--repeats", "0"], "--repeats"),
        (["gait-id", "--synthetic", "--alpha", "-1"], "--alpha"),
        (["demo", "--particles", "0", "--out", "{tmp}/demo"], "--particles"),
        (["track", "--model", "{model}", "--test", "S9"], "S1, S2"),
        (["track", "--model", "{model}", "--test", "synthetic", "--joints", "head,head"], "head"),
    ],
)
def test_user_errors_exit_2_before_any_work(argv, named, tmp_path, synthetic_train, capsys):
    """Bad option values are refused up front, naming the option (and the valid names)."""
    model, _ = synthetic_train
    argv = [a.format(tmp=tmp_path, model=model) for a in argv]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err, err
    assert not (tmp_path / "demo").exists() and not list(tmp_path.glob("model_noext*"))


def test_info_and_track_resolve_the_same_names(data_root, capsys):
    """`info S1` reads the trial `track --test S1` tracks; an unknown name lists the valid ones."""
    capsys.readouterr()
    assert main(["info", "S1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "16_16" in json.dumps(out)
    assert main(["info", "S9"]) == 2
    err = capsys.readouterr().err
    assert "S1, S2" in err and "16_15" in err


@pytest.mark.parametrize("case", ["existing_folder", "under_a_file", "out_is_a_file"])
def test_unwritable_outputs_exit_2_before_any_work(case, tmp_path, capsys):
    """-o / --plot / --out that cannot be written are refused before any work, naming the
    option and the path; nothing is written."""
    a_file = tmp_path / "f.txt"
    a_file.write_text("x")
    argv = {
        "existing_folder": ["train", "--synthetic", "-o", str(tmp_path)],
        "under_a_file": ["train", "--synthetic", "-o", str(tmp_path / "m.npz"), "--plot", str(a_file / "p.png")],
        "out_is_a_file": ["demo", "--out", str(a_file)],
    }[case]
    before = sorted(tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert ("-o" in err or "--plot" in err or "--out" in err) and str(tmp_path) in err, err
    assert sorted(tmp_path.rglob("*")) == before


def test_outputs_go_to_missing_folders_all_at_once(tmp_path, synthetic_train):
    """One rule for every output: missing folders are created; a save that fails leaves
    no partial file behind (the temporary file is removed)."""
    from aspace_jax.core.files import atomic_write
    from aspace_jax.prior import model_file

    model = model_file.load(synthetic_train[0])
    dest = tmp_path / "new" / "deeper" / "walk.npz"
    model_file.save(model, dest)
    assert model_file.load(dest).mean.shape == model.mean.shape
    assert [p.name for p in dest.parent.iterdir()] == ["walk.npz"]

    def boom(fh):
        fh.write(b"half")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "x.bin", boom)
    assert not list(tmp_path.glob("*x.bin*"))


@pytest.mark.slow
def test_demo_without_data_says_how_to_get_it(tmp_path, monkeypatch, capsys):
    """No data folder: the demo runs on the synthetic walker, says how to point at the
    CMU data, and labels its numbers as synthetic instead of setting them beside the
    thesis's."""
    from aspace_jax.datasets import catalogued as datasets

    monkeypatch.delenv("ASPACE_DATA", raising=False)
    monkeypatch.setattr(datasets, "DEFAULT_DATA", tmp_path / "nowhere")
    capsys.readouterr()
    assert main(["demo", "--out", str(tmp_path / "demo"), "--particles", "16", "--runs", "1"]) == 0
    out = capsys.readouterr().out
    assert "--data DIR" in out and "ASPACE_DATA" in out
    assert "synthetic-walker results" in out and "thesis Table 6.3 (frontal" not in out
    # the PFT's run as an animation: frames that move
    from PIL import Image

    gif = Image.open(tmp_path / "demo" / "track_pft.gif")
    assert gif.n_frames > 20
    first = np.asarray(gif.convert("RGB"))
    gif.seek(gif.n_frames - 1)
    assert np.abs(np.asarray(gif.convert("RGB")).astype(int) - first).sum() > 0
    assert "const D = {" in (tmp_path / "demo" / "track_pft.html").read_text()  # and the viewer page


# ----------------------------------------------------------------------------- overwrite policy


@pytest.mark.parametrize(
    "argv,existing",
    [
        (["train", "--synthetic", "-o", "{tmp}/m.npz"], "m.npz"),
        (["train", "--synthetic", "-o", "{tmp}/new.npz", "--plot", "{tmp}/m.png"], "m.png"),
        (["track", "--model", "{model}", "--test", "synthetic", "--plot", "{tmp}/m.png"], "m.png"),
        (["fit-params", "--model", "{model}", "-o", "{tmp}/p.toml"], "p.toml"),
        (["gait-id", "--synthetic", "--plot", "{tmp}/m.png"], "m.png"),
        (["demo", "--out", "{tmp}/demo"], "demo/walk_model.npz"),
        (["experiment", "{cfg}", "--out", "{tmp}/exp"], "exp/results.json"),
        (["report", "--no-run", "--configs", "{tmp}/configs", "--out", "{tmp}/res"], "res/REPORT.md"),
    ],
)
def test_existing_outputs_are_refused_without_force(argv, existing, tmp_path, synthetic_train, capsys):
    """An output that exists (a file, or a folder holding files) is refused before any
    work, exit 2, naming the path and --force; nothing is touched."""
    cfgs = tmp_path / "configs"
    cfgs.mkdir()
    cfg = cfgs / "table_6_3.toml"
    cfg.write_text((REPO / "configs" / "table_6_3.toml").read_text())
    target = tmp_path / existing
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("earlier result\n")
    argv = [a.format(tmp=tmp_path, model=synthetic_train[0], cfg=cfg) for a in argv]
    before = sorted(tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    named = target if existing.count("/") == 0 or argv[0] == "report" else target.parent
    assert str(named) in err and "--force" in err and "Traceback" not in err, err
    assert target.read_text() == "earlier result\n" and sorted(tmp_path.rglob("*")) == before


def test_force_overwrites(tmp_path, capsys):
    out = tmp_path / "m.npz"
    out.write_text("earlier result\n")
    assert main(["train", "--synthetic", "-o", str(out), "--json", "--force"]) == 0
    from aspace_jax.prior import model_file

    assert model_file.load(out).mean.ndim == 2  # replaced by a model
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def test_report_rewrites_a_markdown_file_only_when_named(tmp_path, capsys):
    """report writes <out>/REPORT.md; another Markdown file's generated section only with
    --report FILE (its markers checked before any work); a second run needs --force."""
    from aspace_jax.experiments import report

    cfgs = tmp_path / "configs"
    cfgs.mkdir()
    (cfgs / "table_6_3.toml").write_text((REPO / "configs" / "table_6_3.toml").read_text())
    md = tmp_path / "REPORT.md"
    md.write_text(f"# R\n\nintro\n\n{report.BEGIN}\nold\n{report.END}\n")
    base = ["report", "--no-run", "--configs", str(cfgs), "--out", str(tmp_path / "res")]
    assert main(base) == 0
    assert (tmp_path / "res" / "REPORT.md").is_file() and "old" in md.read_text()
    assert main(base + ["--report", str(md)]) == 2  # res/REPORT.md exists now
    assert main(base + ["--report", str(md), "--force"]) == 0
    assert "old" not in md.read_text() and "intro" in md.read_text() and "table_6_3" in md.read_text()
    plain = tmp_path / "plain.md"
    plain.write_text("no markers\n")
    capsys.readouterr()
    assert main(base + ["--report", str(plain), "--force"]) == 2
    assert "markers" in capsys.readouterr().err and plain.read_text() == "no markers\n"


def test_makefile_targets_run_twice():
    """make demo and make report replace their own outputs (--force); make report names
    REPORT.md, the one place it rewrites the repository's report."""
    text = (REPO / "Makefile").read_text()
    demo = re.search(r"^demo:.*\n\t(.*)$", text, re.M).group(1)
    rep = re.search(r"^report:.*\n\t(.*)$", text, re.M).group(1)
    assert "aspace-jax demo" in demo and "--force" in demo
    assert "aspace-jax report" in rep and "--force" in rep and "--report REPORT.md" in rep


# ----------------------------------------------------------------------------- progress, timing, warnings


def test_track_shows_progress_before_the_result_and_tracks_once(synthetic_model, monkeypatch):
    """In a log (not a terminal) track prints a header and one line per step on stderr,
    all before the result; the tracking runs once, timing included (no second call)."""
    from aspace_jax.evaluation import misfit, protocol

    calls = []
    real = protocol.track_sequence
    # where the sequence is tracked, and where the misfit reference tracks the model's mean performance
    for mod in (protocol, misfit):
        monkeypatch.setattr(mod, "track_sequence", lambda *a, **k: calls.append(1) or real(*a, **k))
    log = io.StringIO()  # stdout and stderr in one stream, as in `cmd > log 2>&1`
    with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        # N=24 compiles here (no other test tracks with it): the timing splits a compiling
        # call; the NPFT, whose program compiles in less than half the PFT's time
        assert (
            main(
                [
                    "track",
                    "--model",
                    str(synthetic_model),
                    "--test",
                    "synthetic",
                    "--cycles",
                    "1",
                    "--tracker",
                    "npft",
                    "--particles",
                    "24",
                    "--runs",
                    "2",
                    "--json",
                ]
            )
            == 0
        )
    lines = log.getvalue().splitlines()
    out = json.loads(lines[-1])
    assert calls == [1, 1]  # the sequence, then the model's own mean performance (the misfit reference)
    assert out["compile_s"] > 0 and 0 < out["ms_per_frame"] < 1000.0 * out["compile_s"] / out["frames"]
    head = next(i for i, l in enumerate(lines) if l.startswith("track: synthetic with model"))
    steps = [i for i, l in enumerate(lines) if re.match(r"track: \d/3 ", l)]
    assert head < steps[0] and steps[-1] < len(lines) - 1
    assert [lines[i].split()[1] for i in steps if "/" in lines[i].split()[1]][-1] == "3/3"
    assert "\r" not in log.getvalue()  # no bar redrawn in place in a log


@pytest.mark.parametrize(
    "argv",
    [
        ["track", "--test", "synthetic"],
        ["fit-params", "-o", "{tmp}/p.toml"],
    ],
)
def test_one_particle_warns_and_goes_on(argv, tmp_path, capsys):
    """--particles 1 runs (exit status as without it: here the missing model) but says
    that one particle is no filter."""
    argv = [a.format(tmp=tmp_path) for a in argv] + ["--model", str(tmp_path / "missing.npz"), "--particles", "1"]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "warning: --particles 1: a particle filter of one particle is not a filter" in err
    assert "missing.npz" in err  # it went on to read the model


def test_frames_without_observation_are_reported(synthetic_model, monkeypatch, capsys):
    """Frames whose observation has no valid point are tracked on the prior alone: track
    says how many and which (indices into the sequence)."""
    from aspace_jax.tracker import observations

    real = observations.observe

    def occluded(*args, **kwargs):
        obs = real(*args, **kwargs)
        return obs._replace(mask=obs.mask.at[3:6].set(False))  # observation index 3 = frame d + 3

    monkeypatch.setattr(observations, "observe", occluded)
    capsys.readouterr()
    assert (
        main(
            [
                "track",
                "--model",
                str(synthetic_model),
                "--test",
                "synthetic",
                "--cycles",
                "1",
                "--view",
                "frontal",
                "--joints",
                "3",
                "--particles",
                "64",
                "--runs",
                "3",
                "--json",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert re.search(r"warning: 3 of \d+ tracked frames had no valid observation \(frames 13, 14, 15\)", err), err
    monkeypatch.setattr(observations, "observe", real)
    assert (
        main(
            [
                "track",
                "--model",
                str(synthetic_model),
                "--test",
                "synthetic",
                "--cycles",
                "1",
                "--view",
                "frontal",
                "--joints",
                "3",
                "--particles",
                "64",
                "--runs",
                "3",
                "--json",
            ]
        )
        == 0
    )
    assert "no valid observation" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "motion,skeleton,warned",
    [
        ("02_01.amc", "16.asf", True),
        ("16_01.amc", "16.asf", False),
        ("walk.amc", "16.asf", False),  # a name without a subject says nothing
    ],
)
def test_skeleton_of_another_subject_warns(motion, skeleton, warned, tmp_path, capsys):
    from tests.test_fuzz import synthetic_amc, synthetic_asf

    (tmp_path / skeleton).write_text(synthetic_asf())
    (tmp_path / motion).write_text(synthetic_amc(frames=5))
    capsys.readouterr()
    assert main(["info", str(tmp_path / motion), "--skeleton", str(tmp_path / skeleton)]) == 0
    err = capsys.readouterr().err
    assert ("warning:" in err and "subject '16'" in err and "subject '02'" in err) == warned, err


def test_train_and_track_take_skeleton(tmp_path, monkeypatch, capsys):
    """train and track, like info, take --skeleton FILE.asf and pass it to the reader of
    the AMC files (here the work after reading is replaced by a stop); without it the
    skeleton is not found and the error names --skeleton; a skeleton of another subject
    than the motion's name is warned about."""
    from aspace_jax.cli import track, train
    from aspace_jax.datasets import catalogued as datasets
    from aspace_jax.io import mocap
    from tests.test_fuzz import synthetic_amc, synthetic_asf

    asf = tmp_path / "skeletons" / "16.asf"
    asf.parent.mkdir()
    asf.write_text(synthetic_asf())
    amc = tmp_path / "02_01.amc"
    amc.write_text(synthetic_amc(frames=5))
    want = mocap.load(amc, asf, trim=False).joints
    seen = {}

    def read_then_stop(name, files, options):
        for f in files:
            seen[name] = mocap.load(f, trim=False, **datasets.load_options(f, options)).joints
        raise ValueError("stop after reading")

    monkeypatch.setattr(
        train, "train_report", lambda *a, files=None, options=None, **k: read_then_stop("train", files, options)
    )
    monkeypatch.setattr(
        track, "track_with_progress", lambda args, rates, options: read_then_stop("track", [args.test], options)
    )
    commands = {
        "train": ["train", str(amc), "-o", str(tmp_path / "m.npz")],
        "track": ["track", "--model", str(tmp_path / "m.npz"), "--test", str(amc), "--runs", "1"],
    }
    for name, argv in commands.items():
        capsys.readouterr()
        assert main(argv + ["--skeleton", str(asf)]) == 2
        err = capsys.readouterr().err
        assert "stop after reading" in err and "warning: " in err and "subject '16'" in err and "subject '02'" in err
        np.testing.assert_array_equal(seen.pop(name), want)
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "skeleton not found" in err and "pass --skeleton FILE.asf" in err and name not in seen, err
        assert main(argv + ["--skeleton", str(tmp_path / "none.asf")]) == 2
        assert f"--skeleton {tmp_path / 'none.asf'}: no such ASF skeleton file" in capsys.readouterr().err


# ----------------------------------------------------------------------------- issue #15 reproduction gaps


def test_demo_with_a_bad_data_folder_leaves_no_folder(tmp_path, monkeypatch, capsys):
    """ASPACE_DATA naming a folder without cmu/ is refused (exit 2, naming it) before the
    demo makes its --out folder; a demo that fails later leaves neither its files nor
    an empty folder (they are written beside --out and moved there at the end)."""
    out = tmp_path / "new" / "demo"
    monkeypatch.setenv("ASPACE_DATA", str(tmp_path / "nonexistent"))
    capsys.readouterr()
    assert main(["demo", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "ASPACE_DATA" in err and str(tmp_path / "nonexistent") in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []

    from aspace_jax.cli import demo

    def fails_after_a_file(action, data, max_b, synthetic_fallback=False, plot=None):
        Path(plot).write_bytes(b"half a demo")  # the first figure is written, then the data turn out bad
        raise ValueError("bad.amc:3: bone 'lfemur': non-finite value 'nan'")

    monkeypatch.delenv("ASPACE_DATA")
    monkeypatch.setattr(demo, "aspace_report", fails_after_a_file)
    assert main(["demo", "--out", str(out), "--data", str(tmp_path / "nonexistent")]) == 2  # --data checked first
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "cmu").mkdir()
    assert main(["demo", "--out", str(out), "--data", str(tmp_path)]) == 2
    assert "non-finite value" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmu"]  # no new/, no new/demo, no partial figure


def test_info_skeleton_that_is_a_directory_or_missing(tmp_path, capsys):
    """--skeleton naming a folder or nothing is an error naming --skeleton, not a warning
    about whose skeleton it is followed by 'not found'."""
    from tests.test_fuzz import synthetic_amc

    amc = tmp_path / "16_01.amc"
    amc.write_text(synthetic_amc(frames=5))
    for skel, said in ((tmp_path, "is a directory"), (tmp_path / "16.asf", "no such ASF skeleton file")):
        capsys.readouterr()
        assert main(["info", str(amc), "--skeleton", str(skel)]) == 2
        err = capsys.readouterr().err
        assert f"--skeleton {skel}: {said}" in err and "warning" not in err and "Traceback" not in err, err


@pytest.mark.parametrize("cut", ["frame_number", "bone_name"])
def test_amc_cut_mid_line_says_truncated_wherever_the_cut(cut, tmp_path, capsys):
    """A file cut in the middle of its last frame's number or of a bone name is named
    truncated (with file and line), not only 'frame number: expected 12, got 1' or
    'unknown bone'."""
    from tests.test_fuzz import synthetic_amc, synthetic_asf

    text = synthetic_amc(frames=12)
    end = text.rindex("\n12\n") + 2 if cut == "frame_number" else text.rindex("lfemur") + 3
    amc = tmp_path / "16_01.amc"
    amc.write_text(text[:end])
    (tmp_path / "16.asf").write_text(synthetic_asf())
    capsys.readouterr()
    assert main(["info", str(amc)]) == 2
    err = capsys.readouterr().err
    line = text[:end].count("\n") + 1
    assert f"{amc}:{line}: " in err and "(file truncated mid-line)" in err and "Traceback" not in err, err
    if cut == "bone_name":  # cut at the line end before it instead: the frame's missing bones say it
        amc.write_text(text[:end].rsplit("\n", 1)[0] + "\n")
        assert main(["info", str(amc)]) == 2
        err = capsys.readouterr().err
        assert "frame 12: missing bone(s)" in err and "lfemur" in err and "(file truncated?)" in err, err


def test_experiment_progress_in_a_log_never_goes_quiet():
    """In a log, the experiment's progress says what runs before its first step and keeps
    printing during a long step (a heartbeat), and every bar stops with the command, also
    when the run fails (no line after it)."""
    import time

    from aspace_jax.cli._common import step_progress

    log = io.StringIO()
    with contextlib.redirect_stderr(log):
        with pytest.raises(RuntimeError):
            with step_progress("exp", what="training", heartbeat=0.2) as make:
                time.sleep(0.5)  # work before the first bar: data, training
                bar = make(2, "exp")
                time.sleep(0.5)  # a long first step
                bar.update()
                raise RuntimeError("the module failed without closing its bar")
        n = len(log.getvalue())
        time.sleep(0.5)
    text = log.getvalue()
    assert len(text) == n  # nothing printed after the command ended
    lines = text.splitlines()
    assert re.match(r"exp: training \(still running, ", lines[0]), lines
    assert any(l.startswith("exp: 0/2 (0.0 s)") for l in lines), lines
    assert any(l.startswith("exp: 0/2 (still running") for l in lines), lines
    assert "exp: 1/2" in text and "\r" not in text


def test_version_and_a_subcommand_s_unknown_option(capsys):
    """--version prints the package's version; an option the subcommand does not know is
    refused with that subcommand's usage line, not the top-level one."""
    from aspace_jax import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"aspace-jax {__version__}"
    with pytest.raises(SystemExit) as exc:
        main(["info", "S1", "--no-such-option"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.startswith("usage: aspace-jax info") and "unrecognized arguments: --no-such-option" in err, err


def test_info_describes_a_model_file(synthetic_train, capsys):
    """`info MODEL.npz` says what the model holds; the numbers are the file's own arrays
    (b, F, d, fps, limb lengths) and the leg proportions computed here from them."""
    from aspace_jax.prior import model_file

    path, summary = synthetic_train
    capsys.readouterr()
    assert main(["info", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    (d,) = json.loads(out.strip().splitlines()[-1])["models"]
    with np.load(path) as z:
        F, b = z["mean"].shape
        lengths = z["lengths"]
        assert (d["b"], d["F"], d["d"]) == (b, F, int(z["d"])) == (5, summary["F"], int(z["d"]))
        assert d["fps"] == pytest.approx(float(z["fps"]))
    assert d["actions"] == [{"name": "", "frames": F, "cyclic": True, "dims": 5}]
    leg = (lengths[4] + lengths[6] + lengths[5] + lengths[7]) / 2.0  # thighs and lower legs
    assert d["limb_proportions"]["l_thigh"] == pytest.approx(lengths[4] / leg, abs=1e-4)
    assert d["limb_lengths_mm"]["torso"] == pytest.approx(1000 * lengths[1], abs=0.01)
    assert "action model: (one action)" in out and "person prior no" in out
    assert main(["info", str(path), "S1"]) == 2
    assert "not both" in capsys.readouterr().err
    assert model_file.describe(model_file.load(path)) == {k: v for k, v in d.items() if k != "file"}


def test_track_keypoints_camera_options_make_the_default_camera(tmp_path):
    """``--camera-height``, ``--tilt`` and ``--fov``/``--focal`` give the default camera
    (`core.camera.default_camera`); with a ``--camera`` file they are refused, and a bad
    value is named by its option."""
    from aspace_jax.cli import track_keypoints
    from aspace_jax.core import camera

    p = build_parser()

    def spec(*extra):
        args = p.parse_args(["track", "--model", "m.npz", "--keypoints", "k.csv", "-o", "o.json", *extra])
        return track_keypoints.camera_spec(args)

    got = spec("--image-size", "1280", "720", "--camera-height", "1.5", "--tilt", "20", "--fov", "90").camera
    want = camera.default_camera(1280, 720, camera_height=1.5, tilt_deg=20.0, fov_deg=90.0).camera
    for a, b in zip(got, want):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(spec("--image-size", "640", "480", "--focal", "800").camera.f) == 800.0
    plain = spec("--image-size", "640", "480").camera  # no option: the level camera 1 m up
    np.testing.assert_array_equal(np.asarray(plain.t), np.asarray(camera.default_camera(640, 480).camera.t))
    camera.save_toml(tmp_path / "cam.toml", camera.default_camera(640, 480))
    with pytest.raises(ValueError, match="--tilt: describes the default camera"):
        spec("--camera", str(tmp_path / "cam.toml"), "--tilt", "10")
    with pytest.raises(ValueError, match=r"^--tilt must be within \(-90, 90\)"):
        spec("--image-size", "640", "480", "--tilt", "95")
    with pytest.raises(ValueError, match=r"argument '--camera-height' must be positive"):
        spec("--image-size", "640", "480", "--camera-height", "-1")
    with pytest.raises(SystemExit):  # argparse: --focal and --fov exclude each other
        spec("--image-size", "640", "480", "--focal", "800", "--fov", "60")
    # without --image-size: the keypoint file's own size (a COCO dataset file), else refused
    args = p.parse_args(["track", "--model", "m.npz", "--keypoints", "k.json", "-o", "o.json"])
    kp = types.SimpleNamespace(image_size=(1920.0, 1080.0))
    assert float(track_keypoints.camera_spec(args, kp).camera.f) == 1920.0
    with pytest.raises(ValueError, match=r"^--image-size: give the image's size"):
        track_keypoints.camera_spec(args, types.SimpleNamespace(image_size=None))


def test_track_keypoints_leg_swap_and_fps_options():
    """--leg-swap is a probability in [0, 1) (named when not); --fps defaults to None,
    the keypoint file's rate or 30 (`track_keypoints.DEFAULT_FPS`), and a bad one is
    named."""
    from aspace_jax.cli import track_keypoints

    p = build_parser()
    base = ["track", "--model", "m.npz", "--keypoints", "k.csv", "-o", "o.json"]
    args = p.parse_args(base)
    assert args.leg_swap == 0.0 and args.fps is None and track_keypoints.DEFAULT_FPS == 30.0
    track_keypoints.check_args(args)
    for bad in ("1", "-0.2"):
        with pytest.raises(ValueError, match=rf"^--leg-swap: expected a probability in \[0, 1\), got {bad}"):
            track_keypoints.check_args(p.parse_args(base + ["--leg-swap", bad]))
    with pytest.raises(ValueError, match=r"^--fps: expected a positive frame rate"):
        track_keypoints.check_args(p.parse_args(base + ["--fps", "0"]))
