#!/usr/bin/env python3
"""Loads every prediction file of a `dfr experiment --report DIR` with tsml-eval itself and
checks that tsml-eval's accuracy equals dfr's.

The Rust tests do not run this (CI has no tsml-eval); they parse the files by the format's
spec instead (tests/tsml_results.rs). Run it by hand:

    python3 -m venv /tmp/tsml && /tmp/tsml/bin/pip install tsml-eval
    dfr experiment BasicMotions --reps 3 --features raw,summary --report /tmp/rep
    /tmp/tsml/bin/python bench/tsml_check.py /tmp/rep

For every `predictions/<dataset>/<method>/testResample<seed>.csv` it checks that
`load_classifier_results` loads it (with tsml-eval's own verification), that the number of
cases equals the number of prediction lines, that the accuracy tsml-eval computes from the
predictions equals the accuracy dfr wrote on the third line, and that it equals the
repetition's accuracy in DIR/results.json. Exit 1 on the first disagreement. Then it hands
every loaded result to tsml-eval's `evaluate_classifiers` (the comparison of classifiers over
datasets and resamples that `evaluate_classifiers_by_problem` runs on files) and prints the mean
accuracy it reports per method.
"""

import contextlib
import io
import json
import math
import sys
import tempfile
import warnings
from pathlib import Path

import tsml_eval
from tsml_eval.evaluation import evaluate_classifiers
from tsml_eval.evaluation.storage import load_classifier_results


def studies(document):
    """Each study object of results.json (one dataset, or several under "studies")."""
    return document["studies"] if "studies" in document else [document]


def json_accuracies(report):
    """(dataset, file key, resample id) -> accuracy, from results.json."""
    out = {}
    for study in studies(json.loads((report / "results.json").read_text())):
        for method, result in study["results"].items():
            for rep in result.get("repetitions", result.get("folds", [])):
                out[(study["dataset"], method.replace("/", "-"), rep["seed"])] = rep["accuracy"]
    return out


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: tsml_check.py REPORT_DIR")
    report = Path(sys.argv[1])
    expected = json_accuracies(report)
    files = sorted(report.glob("predictions/*/*/testResample*.csv"))
    if not files:
        sys.exit(f"no prediction files under {report}/predictions")
    loaded = []
    for path in files:
        dataset, method = path.parent.parent.name, path.parent.name
        seed = int(path.stem.removeprefix("testResample"))
        results = load_classifier_results(str(path))
        loaded.append(results)
        lines = path.read_text().splitlines()
        written = float(lines[2].split(",")[0])
        if results.n_cases != len(lines) - 3:
            sys.exit(f"{path}: tsml-eval read {results.n_cases} cases, the file has {len(lines) - 3}")
        if not math.isclose(results.accuracy, written, abs_tol=1e-12):
            sys.exit(f"{path}: tsml-eval's accuracy {results.accuracy} but dfr wrote {written}")
        dfr = expected.get((dataset, method, seed))
        if dfr is None or not math.isclose(results.accuracy, dfr, abs_tol=1e-12):
            sys.exit(f"{path}: tsml-eval's accuracy {results.accuracy} but results.json has {dfr}")
        print(
            f"{path.relative_to(report)}: {results.n_cases} cases, {results.n_classes} classes, "
            f"accuracy {results.accuracy:.4f} (tsml-eval) = {dfr:.4f} (dfr)"
        )
    print(f"tsml-eval {tsml_eval.__version__} loaded all {len(files)} files; accuracies agree")
    with tempfile.TemporaryDirectory() as out:
        # tsml-eval talks on stdout and warns about figures it cannot draw for few datasets.
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            evaluate_classifiers(loaded, out, eval_name="dfr")
        summary = Path(out) / "dfr" / "Accuracy" / "accuracy_mean.csv"
        print("tsml-eval's evaluate_classifiers, mean accuracy per dataset and method:")
        print(summary.read_text().strip())


if __name__ == "__main__":
    main()
