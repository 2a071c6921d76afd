"""Tables 6.1 and 6.2: gait identification by probabilistic matching (thesis §6.2),
through `aspace_jax.evaluation.gait_id.identification_report` (per-subject models in one shared
aSpace, b = gait.b; full cycles leave-one-out, then every d-window of a random test
cycle per subject, gait.repeats times).

Thesis: 11 CMU subjects, 126 cycles; diagonal mean 81 % (Table 6.1) and 88 % (Table
6.2).  Of our subjects, S2, S16, S35 are in the thesis's tables (S10 is not)."""

from __future__ import annotations

from aspace_jax.evaluation.gait_id import identification_report
from aspace_jax.experiments import common, config

#: thesis diagonal entries (percent) of the subjects we also have: (Table 6.1, Table 6.2)
THESIS_DIAG = {"02": (66.7, 91.28), "16": (40.0, 64.17), "35": (92.86, 69.28)}
THESIS_MEAN = (81.0, 88.0)


def run(cfg: config.GaitConfig, out_dir, progress, data=None) -> dict:

    g = cfg.gait
    bar = progress(1, cfg.experiment.name)
    out, _ = identification_report(
        data,
        b=g.b,
        d=g.d,
        repeats=g.repeats,
        seed=cfg.experiment.seed,
        alpha=g.alpha,
        straight=cfg.data.straight,
        plot=str(out_dir / "confusions.png"),
    )
    bar.update()
    bar.close()
    out["plot"] = "confusions.png"
    out["source"] = common.source_label(out["source"])
    out["thesis_diag"] = {s: THESIS_DIAG.get(s) for s in out["subjects"]}
    out["thesis_diag_mean"] = THESIS_MEAN
    out["figures"] = ["confusions.png"]
    return out


def _matrix(C, labels):
    return common.md_table(
        [[lab] + [common.fmt(v, ".1f") for v in row] for lab, row in zip(labels, C)], ["true \\ pred"] + labels
    )


def markdown(results: dict) -> str:
    labels = [f"S{s}" for s in results["subjects"]]
    diag = []
    for k, s in enumerate(results["subjects"]):
        th = results["thesis_diag"].get(s)
        diag.append(
            [
                f"S{s}",
                results["cycles_per_subject"][s],
                common.fmt(results["confusion_full"][k][k], ".1f"),
                common.fmt(th[0] if th else None, ".1f"),
                common.fmt(results["confusion_subseq"][k][k], ".1f"),
                common.fmt(th[1] if th else None, ".1f"),
            ]
        )
    diag.append(
        [
            "mean",
            "",
            common.fmt(results["full_cycle_diag_mean"], ".1f"),
            common.fmt(results["thesis_diag_mean"][0], ".0f") + " (11 subjects)",
            common.fmt(results["subsequence_diag_mean"], ".1f"),
            common.fmt(results["thesis_diag_mean"][1], ".0f") + " (11 subjects)",
        ]
    )
    return "\n".join(
        [
            f"Gait identification (Tables 6.1, 6.2): {len(labels)} subjects, F = {results['F']}, b = {results['b']}, "
            f"d = {results['d']}, {results['repeats']} repeats; {results['n_full_tests']} full-cycle tests, "
            f"{results['n_subseq_tests']} subsequence tests. Accuracy pooled over tests: full cycles "
            f"{results['full_cycle_accuracy']:.1f} %, subsequences {results['subsequence_accuracy']:.1f} %.",
            "",
            "Correct identifications (diagonal, %), ours vs thesis:",
            "",
            common.md_table(diag, ["subject", "cycles", "full cycle", "thesis 6.1", "d-subsequence", "thesis 6.2"]),
            "",
            "Full cycles (Table 6.1), percent:",
            "",
            _matrix(results["confusion_full"], labels),
            "",
            f"Subsequences of d = {results['d']} (Table 6.2), percent:",
            "",
            _matrix(results["confusion_subseq"], labels),
            "",
            "![confusions.png](confusions.png)",
        ]
    )
