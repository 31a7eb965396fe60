"""``DfrTransformer``: dfr's feature sets as a scikit-learn transformer on 3-D arrays."""

from __future__ import annotations

import json
from typing import Any, Iterable, Optional

import numpy as np

from dfr import _native
from dfr._workspace import bundled_plugins

try:
    from sklearn.base import BaseEstimator, TransformerMixin
except ImportError:  # scikit-learn is optional: the same conventions without it

    class BaseEstimator:  # type: ignore[no-redef]
        """``get_params``/``set_params`` from the constructor's arguments, as scikit-learn's."""

        def get_params(self, deep: bool = True) -> dict:
            import inspect

            names = [
                p for p in inspect.signature(type(self).__init__).parameters if p != "self"
            ]
            return {name: getattr(self, name) for name in names}

        def set_params(self, **params: Any) -> "BaseEstimator":
            for name, value in params.items():
                setattr(self, name, value)
            return self

    class TransformerMixin:  # type: ignore[no-redef]
        """``fit_transform`` as ``fit`` then ``transform``."""

        def fit_transform(self, X: Any, y: Any = None, **fit_params: Any) -> Any:
            return self.fit(X, y, **fit_params).transform(X)


#: The stock feature sets whose stages include the dFr miner (so ``epsilon`` applies).
_WITH_DFR = {"dfr", "dfr+raw", "summary", "summary+raw"}


class DfrTransformer(TransformerMixin, BaseEstimator):
    """A dfr feature set as a scikit-learn transformer.

    ``fit(X, y)`` takes a 3-D array (n_objects, n_sensors, length) of recordings and fits the
    feature set's stages on it (the normaliser's min-max ranges; for ``features="dfr"`` the
    class-wise selection of dFr values, which needs ``y``); ``transform(X)`` gives the
    features of any such array through the fitted stages, one row per object, as a float64
    matrix. ``features`` is a stock set (``summary``: mean, max |dFr|, std and peak t of each
    pair's trend; ``dfr``, ``raw``, ``pca``, ``dfr+raw``, ``summary+raw``), ``timepoints`` the
    T points each recording is resampled to, ``epsilon`` the dFr miner's ε. NaN readings are
    missing values. So ``make_pipeline(DfrTransformer(), RidgeClassifierCV())`` is a time
    series classifier, as aeon's transformers make one.
    """

    def __init__(
        self,
        timepoints: int = 10,
        epsilon: float = 0.01,
        features: str = "summary",
        resample: Optional[str] = None,
        theta: Optional[float] = None,
        plugin_dirs: Optional[Iterable[str]] = None,
    ) -> None:
        self.timepoints = timepoints
        self.epsilon = epsilon
        self.features = features
        self.resample = resample
        self.theta = theta
        self.plugin_dirs = plugin_dirs

    @staticmethod
    def _check(X: Any) -> np.ndarray:
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 3:
            raise ValueError(
                f"expected a 3-D array (n_objects, n_sensors, length), got {X.ndim}-D "
                f"of shape {X.shape}"
            )
        return X

    @staticmethod
    def _sensors(n: int) -> list:
        return [f"s{i}" for i in range(n)]

    def fit(self, X: Any, y: Any = None) -> "DfrTransformer":
        """Fits the feature set's stages on ``X`` (with labels ``y`` when given)."""
        X = self._check(X)
        stage_params = {}
        if self.features in _WITH_DFR:
            stage_params["dfr"] = {"epsilon": float(self.epsilon)}
        engine = _native.FeatureFit(
            [str(p) for p in (self.plugin_dirs or ())], bundled_plugins(), self.features,
            int(self.timepoints), self.resample, self.theta, json.dumps(stage_params),
        )
        labels = ["_"] * X.shape[0] if y is None else [str(v) for v in np.asarray(y).ravel()]
        engine.fit(X, labels, self._sensors(X.shape[1]))
        self.engine_ = engine
        self.n_features_in_ = X.shape[1]
        return self

    def transform(self, X: Any) -> np.ndarray:
        """The features of ``X``: a matrix (n_objects, n_features), rows in ``X``'s order."""
        if not hasattr(self, "engine_"):
            raise _native.DfrError("the transformer is not fitted: call fit first")
        X = self._check(X)
        table = self.engine_.transform(X, self._sensors(X.shape[1]))
        self.feature_names_out_ = np.asarray(table.column_names[2:], dtype=object)
        matrix = table.to_numpy(2)
        # Rows come in the dataset's stored order; put them back in X's.
        order = [int(i[1:]) for i in table.column("object_id")]
        out = np.empty_like(matrix)
        out[order] = matrix
        return out

    def get_feature_names_out(self, input_features: Any = None) -> np.ndarray:
        """The feature names (``a|b|mean`` …) of the last transform."""
        return self.feature_names_out_
