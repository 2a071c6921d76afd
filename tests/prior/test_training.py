"""What an action's training cycles give (`training`): the reports' checks of their
arguments, worded in the library's terms (the parameter at fault), and the reports run
through the ``aspace-jax`` command."""

from types import SimpleNamespace

import numpy as np
import pytest

from aspace_jax.prior import model_file, training


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: training.aspace_report("walk", max_b=0), r"^max_b: expected a positive number, got 0$"),
        (lambda: training.sync_report("walk", b=0), r"^b: expected a positive number of dimensions, got 0$"),
        (lambda: training.train_report(synthetic=True, b=0), r"^b: must be positive, got 0$"),
        (lambda: training.train_report(synthetic=True, d=2), r"^d: must be at least 3 .*, got 2$"),
        (
            lambda: training.train_report(synthetic=True, output="m"),
            r"^output: a model file ends in \.npz, got m \(e\.g\. m\.npz\)$",
        ),
        (lambda: training.train_report(synthetic=True, files=["x.amc"]), r"^files and synthetic: train on one"),
        (lambda: training.parse_actions(" , "), r"^actions: expected a comma list"),
        (lambda: training.parse_actions("walk,swim"), r"^actions: unknown action 'swim'; known: walk, run$"),
        (lambda: training.parse_actions("walk,walk"), r"^actions: an action is named twice in 'walk,walk'$"),
        (lambda: training.train_actions_report("walk,run", b=0), r"^b and b_other: must be positive, got 0 and 5$"),
        (
            lambda: training.train_actions_report("walk,run", b=30, b_other=7),
            r"^b 30 \+ 1 × b_other 7: more than the 36 direction cosines of a posture$",
        ),
        (lambda: training.train_actions_report("walk,run", d=2), r"^d: must be at least 3"),
        (lambda: training.train_actions_report("walk,run", output="m.bin"), r"^output: a model file ends in \.npz"),
    ],
)
def test_bad_arguments_name_the_parameter(call, match):
    """Refused before any data is read, the parameter named as the library calls it."""
    with pytest.raises(ValueError, match=match) as exc:
        call()
    assert "--" not in str(exc.value)


def test_person_needs_two_subjects(monkeypatch):
    one = SimpleNamespace(subject=["00", "00"])
    monkeypatch.setattr(training.datasets, "synthetic_cycles", lambda: one)
    with pytest.raises(ValueError, match=r"^person: the training cycles come from 1 subject\(s\)"):
        training.train_report(synthetic=True, person=True)


def test_train_cli_synthetic(tmp_path, capsys):
    import json

    from aspace_jax.cli import main

    out, png = tmp_path / "walk.npz", tmp_path / "walk.png"
    assert main(["train", "--synthetic", "--b", "5", "-o", str(out), "--plot", str(png), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    m = model_file.load(out)
    assert summary["F"] == m.mean.shape[0] and summary["b"] == m.mean.shape[1] == 5
    assert summary["cycles"] >= 8 and 0.5 < summary["explained"] <= 1.0
    assert png.stat().st_size > 10_000
    assert np.all(np.linalg.eigvalsh(np.asarray(m.noise_cov)) > 0)


def test_cli_user_errors(capsys):
    """A bad training option exits 2 with one line that says what is wrong (the CLI names
    the flag of the parameter the library names), no traceback."""
    from aspace_jax.cli import main

    assert main(["train", "--synthetic", "--b", "0", "-o", "x.npz"]) == 2
    err = capsys.readouterr().err
    assert "b: must be positive, got 0" in err and "Traceback" not in err, err
    assert main(["gait-id", "--d", "1"]) == 2
    err = capsys.readouterr().err
    assert "--d: must be >= 2, got 1" in err and "Traceback" not in err, err


@pytest.mark.realdata
@pytest.mark.slow
def test_walking_aspace_table_real_data(data_root, capsys):
    """§6.3.3 on the CMU walking training cycles: thesis b=5 keeps 94.55 % / 7.68 mm.

    Our 12 cycles of 3 subjects keep 92.5 % at b=5 with 18.7 mm (see REPORT.md)."""
    from aspace_jax.cli import main

    assert main(["aspace", "--action", "walk", "--data", str(data_root), "--max-b", "6", "--json"]) == 0
    import json

    tab = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert tab["cycles"] >= 10
    e5, r5 = tab["explained"][4], tab["error_mm"][4]
    assert 0.88 < e5 < 0.97
    assert 8.0 < r5 < 30.0
    assert all(np.diff(tab["error_mm"]) < 0)
