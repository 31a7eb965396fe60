"""DfrTransformer: a scikit-learn transformer whose features are dfr's."""

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from sklearn.base import clone
from sklearn.linear_model import RidgeClassifierCV
from sklearn.model_selection import train_test_split
from sklearn.pipeline import make_pipeline

import dfr


def recordings(n_per_class=30, length=40, seed=0):
    """Two classes of 3-sensor recordings: in class "up" sensor 0 rises before sensor 1, in
    "down" after it (the order of events dFr mines), each with noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, length)
    X, y = [], []
    for label, (a, b) in (("up", (0.3, 0.6)), ("down", (0.6, 0.3))):
        for _ in range(n_per_class):
            shift = rng.normal(0, 0.03, 2)
            s0 = 1 / (1 + np.exp(-(t - a - shift[0]) * 30))
            s1 = 1 / (1 + np.exp(-(t - b - shift[1]) * 30))
            s2 = rng.normal(0, 1, length).cumsum()
            X.append(np.stack([s0, s1, s2]) + rng.normal(0, 0.02, (3, length)))
            y.append(label)
    return np.asarray(X), np.asarray(y)


def test_a_pipeline_fits_and_scores():
    X, y = recordings()
    Xtr, Xte, ytr, yte = train_test_split(X, y, test_size=0.3, random_state=0, stratify=y)
    pipe = make_pipeline(dfr.DfrTransformer(), RidgeClassifierCV())
    pipe.fit(Xtr, ytr)
    assert pipe.score(Xte, yte) >= 0.9


def test_the_features_are_the_workspace_feature_matrix(tmp_path):
    X, y = recordings(n_per_class=5, length=20)
    features = dfr.DfrTransformer(timepoints=10).fit(X, y).transform(X)
    # The same recordings as a long DataFrame, through the workspace.
    rows = [
        {"object_id": f"o{i}", "label": y[i], "t": k + 1,
         **{f"s{j}": X[i, j, k] for j in range(X.shape[1])}}
        for i in range(len(X)) for k in range(X.shape[2])
    ]
    ws = dfr.Workspace(tmp_path / "ws", progress=False)
    ws.import_frame(pd.DataFrame(rows), name="rec")
    matrix = pa.table(ws.features("rec", features="summary", timepoints=10))
    ids = matrix.column("object_id").to_pylist()
    expected = np.column_stack([c.to_numpy() for c in matrix.columns[2:]])
    expected = expected[np.argsort([int(i[1:]) for i in ids])]
    assert features.shape == (10, 3 * 4)  # 3 pairs × (mean, max_abs, std, peak_t)
    np.testing.assert_array_equal(features, expected)


def test_transform_uses_the_ranges_fitted():
    X, y = recordings(n_per_class=5, length=20)
    fitted = dfr.DfrTransformer().fit(X[::2], y[::2])
    once = fitted.transform(X[1::2])
    # Transforming more objects does not change the features of these.
    both = fitted.transform(np.concatenate([X[1::2], X[::2]]))
    np.testing.assert_array_equal(both[: len(once)], once)


def test_epsilon_reaches_the_miner():
    X, y = recordings(n_per_class=4, length=20)
    a = dfr.DfrTransformer(epsilon=0.01).fit_transform(X, y)
    b = dfr.DfrTransformer(epsilon=1.0).fit_transform(X, y)
    assert a.shape == b.shape and not np.allclose(a, b)


def test_parameters_follow_scikit_learn_conventions():
    t = dfr.DfrTransformer(timepoints=8, features="dfr")
    assert t.get_params()["timepoints"] == 8
    c = clone(t).set_params(epsilon=0.5)
    assert c.get_params()["epsilon"] == 0.5 and c.get_params()["features"] == "dfr"


def test_bad_input_is_refused_clearly():
    with pytest.raises(ValueError, match="3-D"):
        dfr.DfrTransformer().fit(np.zeros((4, 20)))
    with pytest.raises(dfr.DfrError, match="not fitted"):
        dfr.DfrTransformer().transform(np.zeros((2, 2, 20)))
    X, y = recordings(n_per_class=3, length=20)
    fitted = dfr.DfrTransformer().fit(X, y)
    with pytest.raises(ValueError, match="3 sensors"):
        fitted.transform(X[:, :2, :])
    with pytest.raises(dfr.DfrError, match="timepoints|T"):
        dfr.DfrTransformer(timepoints=50).fit(X, y)


def test_the_dfr_feature_set_selects_with_the_labels():
    X, y = recordings(n_per_class=20, length=30)
    Xtr, Xte, ytr, yte = train_test_split(X, y, test_size=0.3, random_state=0, stratify=y)
    pipe = make_pipeline(dfr.DfrTransformer(features="dfr"), RidgeClassifierCV())
    assert pipe.fit(Xtr, ytr).score(Xte, yte) >= 0.9
    names = pipe[0].get_feature_names_out()
    assert len(names) > 0 and all(n.count("|") == 2 for n in names)


def test_repeated_transforms_give_the_same_features():
    X, y = recordings(n_per_class=4, length=20)
    fitted = dfr.DfrTransformer().fit(X, y)
    first = fitted.transform(X[:3])
    fitted.transform(X[3:])
    np.testing.assert_array_equal(fitted.transform(X[:3]), first)
