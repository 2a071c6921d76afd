"""Experiment configs, the runner and the report (thesis ch. 6).

The stored quick result ``tests/fixtures/quick/table_6_3.json`` comes from the reduced
table_6_3 run of `_tiny_table_cfg` in this test environment (float64, see conftest).
Regenerate it after an intended change of the tracker or the model (and say why in the
commit) with

    ASPACE_REGEN_FIXTURES=1 python -m pytest tests/experiments/test_experiments.py -k fixture

which rewrites the file and reports the regeneration as skipped; the comparison with the
stored file is skipped in that run and is checked by the next run without the variable.
"""

import dataclasses
import inspect
import json
import os
from pathlib import Path

import numpy as np
import pytest

from aspace_jax.cli import main
from aspace_jax.core.files import read_toml
from aspace_jax.experiments import config, report, runner

REPO = Path(__file__).resolve().parents[2]
CONFIGS = sorted(p for p in (REPO / "configs").glob("*.toml") if p.name != "cmu.toml")
FIXTURE = REPO / "tests" / "fixtures" / "quick" / "table_6_3.json"
REGEN = bool(os.environ.get("ASPACE_REGEN_FIXTURES"))

MINIMAL = {"experiment": {"name": "x", "kind": "table_6_3"}}


def _raw(**sections):
    raw = json.loads(json.dumps(MINIMAL))
    for k, v in sections.items():
        raw.setdefault(k, {}).update(v)
    return raw


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "raw, key",
    [
        (_raw(tracker={"particels": 5}), "tracker.particels"),
        (_raw(eval={"runs": "30"}), "eval.runs"),
        (_raw(eval={"timing_pass": 1}), "eval.timing_pass"),
        (_raw(tracker={"alpha": True}), "tracker.alpha"),
        (_raw(model={"bs": [3, "4"]}), "model.bs"),
        (_raw(tracker={"variants": ["pft", "fast"]}), "tracker.variants"),
        (_raw(eval={"views": ["top"]}), "eval.views"),
        (_raw(eval={"joint_sets": ["nose"]}), "eval.joint_sets"),
        (_raw(eval={"runs": 0}), "eval.runs"),
        (_raw(data={"frames": 5}), "data.frames"),
        (_raw(quick={"eval": {"rnus": 2}}), "quick.eval.rnus"),
        (_raw(quick={"experiment": {"seed": 2}}), "quick.experiment"),
        (_raw(quick={"eval": {"runs": -1}}), "quick.eval.runs"),
        (_raw(quick={"data": {"frames": 5}}), "data.frames"),
        (_raw(tracker={"resampling": "stratified"}), "tracker.resampling"),
        (_raw(model={"mu": "small"}), "model.mu"),
        ({**MINIMAL, "eval": [1, 2]}, "eval"),
        (_raw(data={"straight": True}), "data.straight"),  # a key of gait identification only
        (_raw(tracker={"alpha": float("nan")}), "tracker.alpha"),  # TOML has nan and inf
        (_raw(tracker={"gamma": float("inf")}), "tracker.gamma"),
        (_raw(model={"b": 100}), "model.b"),  # more dimensions than a posture has
        (_raw(model={"bs": [3, 37]}), "model.bs"),
        ({"experiment": {"name": "x", "kind": "sync_4_11"}, "sync": {"b": 40}}, "sync.b"),
        ({"experiment": {"name": "x", "kind": "table_6_1_2"}, "gait": {"b": 99}}, "gait.b"),
        ({"experiment": {"kind": "table_6_3"}}, "experiment.name"),
        ({"experiment": {"name": "x"}}, "experiment.kind"),
        ({"experiment": {"name": "x", "kind": "table_9_9"}}, "experiment.kind"),
        ({"experiment": {"name": "x", "kind": "sync_4_11"}, "tracker": {"particles": 5}}, "tracker"),
    ],
)
def test_validation_errors_name_the_key(raw, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        config.validate(raw, "cfg.toml")


def test_unknown_section_is_named():
    with pytest.raises(ValueError, match="trackr"):
        config.validate(_raw(trackr={"particles": 5}), "cfg.toml")


def test_unknown_kind_is_named():
    with pytest.raises(ValueError, match="experiment.kind"):
        runner.module_for("table_9_9")


def _toml(tmp_path, text: str) -> Path:
    path = tmp_path / "cfg.toml"
    path.write_text('[experiment]\nname = "x"\nkind = "table_6_3"\n' + text)
    return path


@pytest.mark.parametrize(
    "text, key, what",
    [
        ("[eval]\nrnus = 2\n", "eval.rnus", "unknown key"),
        ("[tracker]\nparticles = 50.0\n", "tracker.particles", "must be int"),
        ("[quick.eval]\nruns = true\n", "quick.eval.runs", "must be int"),
        ("[model]\nbs = 5\n", "model.bs", "must be a list of int"),
    ],
)
def test_loader_errors_name_file_and_key(tmp_path, text, key, what):
    path = _toml(tmp_path, text)
    with pytest.raises(ValueError) as exc:
        config.load(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and f"'{key}'" in msg and what in msg, msg


def test_loader_missing_key_names_file_and_key(tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text('[experiment]\nkind = "sync_4_11"\n[sync]\nb = 8\n')
    with pytest.raises(ValueError, match=rf"^{path}: missing key 'experiment\.name'$"):
        config.load(path)


def test_loader_types_follow_the_annotations():
    cfg = config.validate(_raw(tracker={"alpha": 30, "variants": ["npft"]}, model={"mu": 0}))
    assert isinstance(cfg, config.TrackingConfig) and type(cfg.experiment) is config.Experiment
    assert cfg.tracker.alpha == 30.0 and isinstance(cfg.tracker.alpha, float) and isinstance(cfg.model.mu, float)
    assert cfg.tracker.variants == ("npft",) and cfg.eval == config.Eval()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tracker.particles = 5  # noqa: B003 (frozen: a run cannot change its config)


def test_cli_bad_config_exits_2_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[experiment]\nname = "x"\nkind = "table_6_3"\n[eval]\nruns = "many"\n')
    assert main(["experiment", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "eval.runs" in capsys.readouterr().err
    assert main(["experiment", str(tmp_path / "missing.toml")]) == 2


def test_config_not_utf8_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'[experiment]\nname = "caf\xe9"\nkind = "table_6_3"\n')
    with pytest.raises(ValueError, match=rf"^{bad}: not valid TOML \(not UTF-8"):
        config.load(bad)


def test_b_beyond_the_data_names_file_and_key_and_writes_nothing(tmp_path, capsys):
    """model.b = 100: refused when the config is read, exit 2, the file and key named,
    no output folder (nor its parents) left behind."""
    path = _toml(tmp_path, "[model]\nb = 100\n")
    out = tmp_path / "results" / "x"
    capsys.readouterr()
    assert main(["experiment", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: key 'model.b' must be <= 36" in err and "direction cosines" in err, err
    assert not (tmp_path / "results").exists()


@pytest.mark.realdata
@pytest.mark.parametrize(
    "text, key",
    [
        ('[data]\ntests = ["S1", "S9"]\n', "data.tests"),
        ('[data]\ntests = ["S1"]\ntest_cycles = 9\n', "data.test_cycles"),
        ('[data]\naction = "swim"\n', "data.action"),
        ('[tracker]\nparams_file = "no/such/params.toml"\n', "tracker.params_file"),
    ],
)
def test_config_the_data_cannot_support_fails_before_any_output(tmp_path, capsys, data_root, text, key):
    """A config the data cannot support (an unknown test sequence, more cycles than it
    has, an unknown action, a missing parameter file) fails before the model is trained,
    exit 2, the file and key named; the output folder is never created."""
    path = _toml(tmp_path, text)
    out = tmp_path / "results" / "x"
    capsys.readouterr()
    assert main(["experiment", str(path), "--out", str(out), "--data", str(data_root)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: key '{key}'" in err and "Traceback" not in err, err
    assert not (tmp_path / "results").exists()


def _stub_module(fail: bool = False):
    """An experiment module that reports 4 steps, writes a figure and (fail) then breaks."""
    from types import SimpleNamespace

    def run(cfg, out_dir, progress, data=None):
        bar = progress(4, cfg.experiment.name)
        for k in range(4):
            bar.update(what=f"cell {k}")
        bar.close()
        (out_dir / "fig.png").write_bytes(b"png")
        if fail:
            raise RuntimeError("interrupted")
        return {"value": 1.5, "figures": ["fig.png"], "timing": {"cells": []}}

    return SimpleNamespace(run=run, markdown=lambda res: f"stub table {res['value']}")


def test_a_failed_run_leaves_no_folder(tmp_path, monkeypatch):
    """The files of an experiment appear together at its end: a run that breaks half-way
    leaves neither a half-filled nor an empty folder (nor the parents made for it)."""
    monkeypatch.setattr(runner, "check_data", lambda *a, **k: None)
    monkeypatch.setattr(runner, "module_for", lambda kind, source="config": _stub_module(fail=True))
    cfg = config.validate(MINIMAL)
    with pytest.raises(RuntimeError):
        runner.run_experiment(cfg, tmp_path / "results" / "x")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(runner, "module_for", lambda kind, source="config": _stub_module())
    runner.run_experiment(cfg, tmp_path / "results" / "x")
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["x"]  # no temporary folder left
    assert sorted(p.name for p in (tmp_path / "results" / "x").iterdir()) == [
        "config.json",
        "fig.png",
        "results.json",
        "table.md",
        "timing.json",
    ]


def test_experiment_cli_header_and_progress_before_the_result(tmp_path, monkeypatch):
    """In a log, experiment prints what it runs, then its progress, then the table."""
    import contextlib
    import io

    monkeypatch.setattr(runner, "check_data", lambda *a, **k: None)
    monkeypatch.setattr(runner, "module_for", lambda kind, source="config": _stub_module())
    path = _toml(tmp_path, "")
    log = io.StringIO()
    with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        assert main(["experiment", str(path), "--out", str(tmp_path / "out")]) == 0
    lines = log.getvalue().splitlines()
    head = lines.index(next(l for l in lines if l.startswith("experiment x (table_6_3) from")))
    steps = [i for i, l in enumerate(lines) if l.startswith("x: ")]
    table = lines.index("stub table 1.5")
    assert head < steps[0] and steps[-1] < table and "x: 4/4 cell 3" in lines[steps[-1]]


def test_progress_on_a_terminal_and_in_a_log(monkeypatch):
    """A bar redrawn in place on a terminal; in a log one line per step, at most one per
    `every` seconds (the first and the last always); quiet prints nothing; the
    heartbeat says a long step is still running."""
    import io
    import sys
    import time

    from aspace_jax.experiments.common import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    def shown(make, steps=5, **kw):
        buf = make()
        monkeypatch.setattr(sys, "stderr", buf)
        p = Progress(steps, "job", **kw)
        for k in range(steps):
            p.update(what=f"step {k}")
        p.close()
        monkeypatch.undo()
        return buf.getvalue()

    tty = shown(Tty)
    assert tty.count("\r") == 5 and "job: [####################] 5/5 step 4" in tty and tty.endswith("\n")
    assert "[####" in tty.split("\r")[2]  # 1 of 5 steps: a fifth of the bar
    every_step = shown(io.StringIO, every=0.0).splitlines()
    assert [l.split(" (")[0] for l in every_step] == [f"job: {k}/5 step {k - 1}" for k in range(1, 6)]
    sparse = shown(io.StringIO, every=3600.0).splitlines()
    assert [l.split(" (")[0] for l in sparse] == ["job: 1/5 step 0", "job: 5/5 step 4"]
    assert shown(io.StringIO, quiet=True) == ""
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    with Progress(2, "slow", heartbeat=0.05, every=0.0) as p:
        p.note("compiling")
        time.sleep(0.3)
        p.update()
    monkeypatch.undo()
    assert "slow: 0/2 compiling (still running" in buf.getvalue()


def test_override_is_checked():
    cfg = config.validate(MINIMAL)
    small = config.override(cfg, eval={"runs": 2})
    assert small.eval.runs == 2 and cfg.eval.runs == 30 and small.tracker == cfg.tracker
    with pytest.raises(ValueError, match=r"override: unknown key 'eval\.rnus'"):
        config.override(cfg, eval={"rnus": 2})
    with pytest.raises(ValueError, match=r"override: key 'data\.frames'"):
        config.override(cfg, data={"frames": 5})


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_every_config_loads(path):
    cfg = config.load(path)
    assert cfg.experiment.name == path.stem
    assert isinstance(cfg, config.KINDS[cfg.experiment.kind])
    assert cfg.quick, f"{path.name}: needs a [quick] table"
    quick = config.apply_quick(cfg)
    assert not quick.quick and quick.experiment == cfg.experiment
    for section, vals in cfg.quick.items():
        assert {k: getattr(getattr(quick, section), k) for k in vals} == dict(vals)
    mod = runner.module_for(cfg.experiment.kind)  # every config can run
    assert callable(mod.run) and callable(mod.markdown)


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_every_config_round_trips(path):
    """File -> typed config -> JSON (as config.json writes it, plus [quick]) -> the same
    typed config; every key of the file is in it with the file's value."""
    cfg = config.load(path)
    doc = json.loads(json.dumps(config.to_dict(cfg)))
    doc["quick"] = {s: dict(v) for s, v in cfg.quick.items()}
    assert config.validate(json.loads(json.dumps(doc)), "round trip") == cfg
    raw = read_toml(path)
    for section, vals in raw.items():
        for k, v in vals.items():
            if section == "quick":
                assert cfg.quick[k] == {kk: (tuple(vv) if isinstance(vv, list) else vv) for kk, vv in v.items()}
            else:
                assert doc[section][k] == v, f"{section}.{k}"


def test_learnt_vs_thesis_tracks_with_the_tracker_table(monkeypatch, tmp_path):
    """The learnt-vs-thesis comparison and the fit track with the [tracker] table's N,
    b_filt, max_rounds and resampling (`common.tracker_setup`, as every other
    experiment), not with the tracker's defaults.  Training, data and the fit are stubbed:
    this checks what reaches `learn.compare_params` and `learn.fit_tracker_params`."""
    from types import SimpleNamespace

    from aspace_jax.experiments import common, learnt_vs_thesis
    from aspace_jax.plots import figures as plots
    from aspace_jax.tracker import TrackerParams
    from aspace_jax.tuning import fit as learn

    cfg = config.override(
        config.load(REPO / "configs" / "learnt_vs_thesis.toml"),
        tracker={"resampling": "systematic", "b_filt": 2, "particles": 64, "max_rounds": 7},
    )
    seq = SimpleNamespace(name="S1", trial="t", frames=(0, 40), joints=np.zeros((40, 15, 3)), cycles=1, source="cmu")
    seen = {}

    def fit(*args, config, **kwargs):
        seen["fit"] = config
        return TrackerParams.defaults(), {"objective": np.zeros(3)}

    def compare(*args, configs, **kwargs):
        seen["compare"] = configs
        return {}

    monkeypatch.setattr(common, "train_model", lambda cfg, data=None: (SimpleNamespace(d=10), {}))
    monkeypatch.setattr(common, "test_sequences", lambda cfg, data=None: [seq])
    monkeypatch.setattr(learn, "load_train_sequences", lambda *args: (None, ["t"]))
    monkeypatch.setattr(learn, "fit_tracker_params", fit)
    monkeypatch.setattr(learn, "compare_params", compare)
    monkeypatch.setattr(plots, "lines_vs", lambda *args, **kwargs: None)
    learnt_vs_thesis.run(
        cfg, tmp_path, lambda total, label="": SimpleNamespace(update=lambda: None, close=lambda: None)
    )
    got = {v: (c.n_particles, c.b_filt, c.max_rounds, c.resampling, c.variant) for v, c in seen["compare"].items()}
    assert got == {"pft": (64, 2, 7, "systematic", "pft"), "npft": (64, 0, 7, "systematic", "npft")}
    f = seen["fit"]
    assert (f.n_particles, f.b_filt, f.max_rounds, f.resampling) == (cfg.learn.particles, 2, 7, "systematic")


def test_every_kind_has_a_config():
    kinds = {config.load(p).experiment.kind for p in CONFIGS}
    assert set(config.KINDS) == kinds


# ----------------------------------------------------------------------------- end to end


def _tiny_table_cfg():
    """configs/table_6_3.toml with its [quick] table shrunk further: S1 only, PFT, lateral,
    both joint sets (2 cells, one compilation), 30 frames, N=50, 3 runs."""
    raw = read_toml(REPO / "configs" / "table_6_3.toml")
    q = raw.setdefault("quick", {})
    q.setdefault("data", {}).update(tests=["S1"], frames=30)
    q.setdefault("tracker", {}).update(particles=50, variants=["pft"])
    q.setdefault("eval", {}).update(runs=3, views=["lateral"], joint_sets=["all", "3"], timing_pass=False)
    return config.validate(raw, "table_6_3 (test)")


@pytest.fixture(scope="module")
def tiny_table(data_root, tmp_path_factory):
    """The tiny table run twice into two folders."""
    cfg = _tiny_table_cfg()
    outs = [tmp_path_factory.mktemp("t63") / name for name in ("a", "b")]
    res = [runner.run_experiment(cfg, o, quick=True, data=data_root) for o in outs]
    return cfg, outs, res


@pytest.mark.realdata
@pytest.mark.slow
def test_table_6_3_quick_writes_its_files(tiny_table, data_root):
    _, (out, _), (res, _) = tiny_table
    for f in ("table.md", "results.json", "timing.json", "config.json", "table_6_3.png"):
        assert (out / f).is_file(), f
    assert len(res["cells"]) == 2 and {c["joints"] for c in res["cells"]} == {"all", "3"}
    assert all(np.isfinite(c["mean_mm"]) and c["runs"] == 3 for c in res["cells"])
    assert res["cells"][0]["thesis_mean_mm"] == 14.80
    md = (out / "table.md").read_text()
    assert "14.80" in md and "Wall time" in md
    assert str(data_root) not in json.dumps(res) and res["sequences"][0]["source"].startswith("cmu")
    assert "seconds" not in json.dumps(res) and "wall" not in json.dumps(res)


@pytest.mark.realdata
@pytest.mark.slow
def test_table_6_3_quick_is_deterministic(tiny_table):
    _, (a, b), _ = tiny_table
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()


def _leaves(obj, path=""):
    """Flatten a JSON object: {path: leaf}."""
    if isinstance(obj, dict):
        return {k: v for key, val in obj.items() for k, v in _leaves(val, f"{path}.{key}").items()}
    if isinstance(obj, list):
        return {k: v for i, val in enumerate(obj) for k, v in _leaves(val, f"{path}[{i}]").items()}
    return {path: obj}


def _assert_close(got, want, what: str):
    """Same keys and leaves; numbers to rel 1e-6 (a refactor may move the last digits)."""
    g, w = _leaves(got), _leaves(want)
    assert g.keys() == w.keys(), what
    for k, v in w.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            assert g[k] == pytest.approx(v, rel=1e-6, abs=1e-9), f"{what}{k}"
        else:
            assert g[k] == v, f"{what}{k}"


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.skipif(REGEN, reason="ASPACE_REGEN_FIXTURES is set: the fixture is rewritten, not compared")
def test_table_6_3_quick_matches_stored_fixture(tiny_table):
    """REPORT numbers re-derived: the quick cells equal the stored quick result."""
    _, (out, _), _ = tiny_table
    got = json.loads((out / "results.json").read_text())
    want = json.loads(FIXTURE.read_text())
    _assert_close(got["cells"], want["cells"], "cells")
    _assert_close(got["train"], want["train"], "train")


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.skipif(not REGEN, reason="set ASPACE_REGEN_FIXTURES=1 to rewrite the stored fixture")
def test_table_6_3_quick_regenerate_fixture(tiny_table):
    """Rewrites the stored quick result from this run; never a comparison (it would
    compare the file with itself), so it ends as a skip that says what it wrote."""
    _, (out, _), _ = tiny_table
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    FIXTURE.write_text(json.dumps(json.loads((out / "results.json").read_text()), sort_keys=True, indent=1) + "\n")
    pytest.skip(f"regenerated {FIXTURE.relative_to(REPO)}; run again without ASPACE_REGEN_FIXTURES to compare")


@pytest.mark.realdata
@pytest.mark.slow
def test_report_assembles_from_existing_results(tiny_table, tmp_path):
    cfg_dir = tmp_path / "configs"
    cfg_dir.mkdir()
    (cfg_dir / "table_6_3.toml").write_text((REPO / "configs" / "table_6_3.toml").read_text())
    _, (out, _), _ = tiny_table
    dest = tmp_path / "results" / "quick" / "table_6_3"
    dest.mkdir(parents=True)
    for f in out.iterdir():
        (dest / f.name).write_bytes(f.read_bytes())
    md = tmp_path / "REPORT.md"
    md.write_text(f"# R\n\nintro\n\n{report.BEGIN}\nold\n{report.END}\n\noutro\n")
    written = report.build(cfg_dir, tmp_path / "results", quick=True, reuse=True, report_md=md)
    text = md.read_text()
    assert "intro" in text and "outro" in text and "old" not in text
    assert "results/quick/table_6_3/table_6_3.png" in text
    assert "aspace-jax experiment configs/table_6_3.toml --quick" in text
    assert (tmp_path / "results" / "quick" / "REPORT.md") in written


def _once(fn):
    """``fn`` memoised on its arguments (defaults applied, so that a call naming a
    default and one leaving it out share their result)."""
    seen = {}

    def call(*args, **kwargs):
        bound = inspect.signature(fn).bind(*args, **kwargs)
        bound.apply_defaults()
        key = tuple(bound.arguments.items())
        if key not in seen:
            seen[key] = fn(*args, **kwargs)
        return seen[key]

    return call


@pytest.mark.realdata
@pytest.mark.slow
def test_loso_leaves_the_subject_out(data_root, tmp_path, monkeypatch):
    """Leave-one-subject-out: each fold trains on every other subject's straight cycles
    (mirror images of the subject left out included among what is left out) and tracks
    the subject's own trials; the quick run writes per-subject rows and the mean."""
    import types

    from aspace_jax.core import body
    from aspace_jax.datasets import catalogued as datasets
    from aspace_jax.experiments import loso
    from aspace_jax.tracker import person

    # the same cycles are cut five times below (here, in each `folds` and in the run):
    # read each set of files once
    monkeypatch.setattr(datasets, "action_cycles", _once(datasets.action_cycles))
    cfg = config.load(REPO / "configs" / "loso.toml")
    cyc = datasets.action_cycles("walk", data_root, split=None, straight=True)
    folds, _ = loso.folds(cfg, data_root)
    # every subject with two straight cycles or more; 26 (one cycle) only trains
    assert [f[0] for f in folds] == ["02", "05", "06", "07", "08", "09", "10", "16", "35"]
    for subject, train, trials, owners in folds:
        assert len(train) == len(owners) == sum(s != subject for s in cyc.subject)
        assert "26" in owners and subject not in owners
        assert trials and all(t.startswith(subject + "_") for t in trials)
    mirrored, _ = loso.folds(config.override(cfg, model={"mirror": True}), data_root)
    cyc_m = datasets.action_cycles("walk", data_root, split=None, straight=True, mirror=True)
    # every subject left out has its mirror image (26's one straight cycle mirrored starts
    # half a cycle away, outside its catalogued span)
    assert {f[0] + "~m" for f in folds} <= {s for s in cyc_m.subject if s.endswith("~m")}
    for (s, train, _, _), (_, train_m, _, _) in zip(folds, mirrored):
        # the others and their mirror images; neither the subject nor its mirror image
        assert len(train_m) == sum(sub.split("~")[0] != s for sub in cyc_m.subject) > len(train)
    # people of motion files (configs/loso_lab.toml): each trains every fold that does
    # not leave it out, and is left out in turn, tracked on its own file
    files = ["other/btk_pig/BELT_C_walk.c3d", "other/pycgm_sample/pyCGM_Test_walk.c3d"]
    labbed, _ = loso.folds(config.override(cfg, data={"files": files}), data_root)
    by = {f[0]: f for f in labbed}
    assert list(by) == [f[0] for f in folds] + ["BELT_C_walk", "pyCGM_Test_walk"]
    for subject, train, _, owners in folds:
        assert by[subject][3] == owners + ["BELT_C_walk"] * 2 + ["pyCGM_Test_walk"] * 2
        assert len(by[subject][1]) == len(train) + 4
    _, train, trials, owners = by["BELT_C_walk"]
    # every catalogued cycle and the other lab person's two
    assert trials == [files[0]] and len(train) == len(owners) == len(cyc.joints) + 2
    assert owners == list(cyc.subject) + ["pyCGM_Test_walk"] * 2
    # BELT_C's 100 Hz cycles at the catalogue's 120 Hz: (its 98 and 101 frames) x 1.2
    assert [len(j) for j, o in zip(by["02"][1], by["02"][3]) if o == "BELT_C_walk"] == [117, 121]
    # alone, the 100 Hz file is still resampled to the catalogue's rate
    alone, _ = loso.folds(config.override(cfg, data={"files": files[:1], "subjects": ["35"]}), data_root)
    assert [len(j) for j, o in zip(alone[0][1], alone[0][3]) if o == "BELT_C_walk"] == [117, 121]
    for bad, match in (
        (["other/none.c3d"], r"data\.files.*none\.c3d"),
        (["cmu/16/16_15.amc"], r"data\.files.*catalogued trials or subjects"),
    ):
        with pytest.raises(ValueError, match=match):
            loso.folds(config.override(cfg, data={"files": bad}), data_root)
    with pytest.raises(ValueError, match=r"data\.files.*BELT_C_walk named by more than one file"):
        loso.folds(config.override(cfg, data={"files": [files[0], str(data_root / files[0])]}), data_root)
    (seq,) = loso.sequences(files[0], data_root)
    missing = np.isnan(seq.joints).any(axis=2)
    assert missing[:, body.HEAD].any() and not np.delete(missing, body.HEAD, axis=1).any()
    whole = seq.joints[~missing.any(axis=1)]
    floors = loso.floors_mm(train, owners, seq.joints, bs=(5,))
    assert floors == loso.floors_mm(train, owners, whole, bs=(5,)) and np.isfinite(floors["plain"][5])
    stub = types.SimpleNamespace(space=types.SimpleNamespace(mean=np.zeros(36)))
    np.testing.assert_allclose(
        person.oracle_offset(stub, seq.joints), np.asarray(body.directions(whole)).mean(axis=0), rtol=1e-12
    )
    quick = config.override(
        cfg,
        data={"subjects": ["35"], "frames": 40},
        tracker={"particles": 30, "variants": ["pft"]},
        eval={"runs": 2, "views": ["lateral"], "joint_sets": ["all"], "timing_pass": False},
    )
    res = runner.run_experiment(quick, tmp_path, data=data_root)
    # all joints seen: the person's offset estimated (the row says with what), and the ceiling
    row, ceiling = res["cells"]
    assert (row["tracker"], ceiling["tracker"]) == ("pft", "pft-ceiling")
    assert row["subject"] == "35" and 5.0 < row["mean_mm"] < 80.0 and 5.0 < ceiling["mean_mm"] < 80.0
    assert row["person"] and not ceiling["person"] and res["person"]["b_observed"] == 10
    # all joints: in the config's b_many directions (the ceiling too), not b_observed
    assert row["b"] == ceiling["b"] == res["person"]["b_many"] == 15
    assert res["subjects"][0]["floor_mm"] > 0 and res["summary"][0]["mean_mm"] == pytest.approx(row["mean_mm"])
    assert (tmp_path / "table.md").read_text().count("| 35 |") == 2  # the errors and the floors
    floors = res["subjects"][0]["floors_mm"]
    # more directions lower the floor, and so does freeing the postures of the people's offsets
    assert floors["plain"]["5"] > floors["plain"]["10"] > floors["plain"]["15"]
    assert floors["offset_free"]["5"] < floors["plain"]["5"]
