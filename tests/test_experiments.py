"""Experiment configs, the runner and the report (thesis ch. 6).

The stored quick result ``tests/fixtures/quick/table_6_3.json`` comes from the reduced
table_6_3 run of `_tiny_table_cfg` in this test environment (float64, see conftest).
Regenerate it after an intended change of the tracker or the model with

    ASPACE_REGEN_FIXTURES=1 python -m pytest tests/test_experiments.py -k fixture
"""

import json
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from aspace_jax.cli import main
from aspace_jax.experiments import config, report, runner

REPO = Path(__file__).resolve().parents[1]
CONFIGS = sorted(p for p in (REPO / "configs").glob("*.toml") if p.name != "cmu.toml")
FIXTURE = REPO / "tests" / "fixtures" / "quick" / "table_6_3.json"

MINIMAL = {"experiment": {"name": "x", "kind": "table_6_3"}}


def _raw(**sections):
    raw = json.loads(json.dumps(MINIMAL))
    for k, v in sections.items():
        raw.setdefault(k, {}).update(v)
    return raw


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("raw, key", [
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
    (_raw(quick={"eval": {"runs": -1}}), "eval.runs"),
    ({"experiment": {"kind": "table_6_3"}}, "experiment.name"),
])
def test_validation_errors_name_the_key(raw, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        config.validate(raw, "cfg.toml")


def test_unknown_section_is_named():
    with pytest.raises(ValueError, match="trackr"):
        config.validate(_raw(trackr={"particles": 5}), "cfg.toml")


def test_unknown_kind_is_named(tmp_path):
    cfg = config.validate({"experiment": {"name": "x", "kind": "table_9_9"}})
    with pytest.raises(ValueError, match="experiment.kind"):
        runner.run_experiment(cfg, tmp_path)


def test_cli_bad_config_exits_2_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[experiment]\nname = "x"\nkind = "table_6_3"\n[eval]\nruns = "many"\n')
    assert main(["experiment", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "eval.runs" in capsys.readouterr().err
    assert main(["experiment", str(tmp_path / "missing.toml")]) == 2


def test_override_is_checked():
    cfg = config.validate(MINIMAL)
    assert config.override(cfg, eval={"runs": 2})["eval"]["runs"] == 2
    with pytest.raises(ValueError, match="eval.rnus"):
        config.override(cfg, eval={"rnus": 2})


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_every_config_loads(path):
    cfg = config.load(path)
    assert cfg["experiment"]["name"] == path.stem
    config.check_values(config.apply_quick(cfg))
    assert cfg["quick"], f"{path.name}: needs a [quick] table"
    mod = runner.module_for(cfg["experiment"]["kind"])  # every config can run
    assert callable(mod.run) and callable(mod.markdown)


def test_every_kind_has_a_config():
    kinds = {config.load(p)["experiment"]["kind"] for p in CONFIGS}
    assert set(runner.REGISTRY) <= kinds


# ----------------------------------------------------------------------------- end to end


def _tiny_table_cfg():
    """configs/table_6_3.toml with its [quick] table shrunk further: S1 only, PFT, lateral,
    both joint sets (2 cells, one compilation), 30 frames, N=50, 3 runs."""
    raw = tomllib.loads((REPO / "configs" / "table_6_3.toml").read_text())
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


def _numbers(obj, path=""):
    """Flatten the numeric leaves of a JSON object: {path: value}."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            out.update(_numbers(v, f"{path}.{k}"))
        return out
    if isinstance(obj, list):
        out = {}
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{path}[{i}]"))
        return out
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return {path: float(obj)}
    return {}


@pytest.mark.realdata
@pytest.mark.slow
def test_table_6_3_quick_matches_stored_fixture(tiny_table):
    """REPORT numbers re-derived: the quick cells equal the stored quick result."""
    _, (out, _), _ = tiny_table
    got = json.loads((out / "results.json").read_text())
    if os.environ.get("ASPACE_REGEN_FIXTURES"):
        FIXTURE.parent.mkdir(parents=True, exist_ok=True)
        FIXTURE.write_text(json.dumps(got, sort_keys=True, indent=1) + "\n")
    want = json.loads(FIXTURE.read_text())
    g, w = _numbers(got["cells"]), _numbers(want["cells"])
    assert g.keys() == w.keys()
    for k in w:
        assert g[k] == pytest.approx(w[k], rel=1e-6, abs=1e-9), k
    assert got["train"] == want["train"]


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
