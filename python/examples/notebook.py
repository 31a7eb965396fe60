# %% [markdown]
# # dfr from Python: mine the MIRA robot, query its trends, classify with scikit-learn
#
# A notebook-style script (cells marked `# %%`; VS Code, Jupytext and Spyder run them one by
# one, `python notebook.py` runs them all). It needs the package (`pip install` the wheel, see
# docs/python.md), the stock plugins (`DFR_PLUGIN_PATH=target/release` or the wheel's bundled
# ones), and pandas + pyarrow + scikit-learn for the last cells.

# %%
import tempfile
from pathlib import Path

import numpy as np

import dfr

work = Path(tempfile.mkdtemp(prefix="dfr-notebook-"))
ws = dfr.Workspace(work / "ws")

# %% [markdown]
# ## A dataset: the simulated MIRA robot (14 actions × 20 recordings, 12 sensors)

# %%
print(ws.simulate_mira())
print(ws.datasets().to_pandas()[["name", "objects", "sensors", "classes"]])

# %% [markdown]
# ## Mining: every sensor pair's dFr trend, T = 10 points per recording

# %%
run = ws.mine("mira", timepoints=10, epsilon=0.01)
print(f"run {run.id}: {run.report['dfr_values']} dFr values")

# %% [markdown]
# ## Queries: which pairs of the `lift` action peak at t = 6? (`dfr trends RUN --peak-at 6
# --class lift`)

# %%
lift = run.trends(peak_at=6, class_="lift").to_pandas()
print(lift[["a", "b", "peak_t", "peak_value", "support"]].head(10))

# The strongest pairs of every class, as polars (no copy: Arrow crosses as it is).
try:
    import polars as pl

    top = pl.DataFrame(run.trends(top=5))
    print(top.select("class", "a", "b", "peak_t", "peak_value"))
except ImportError:
    pass

# %% [markdown]
# ## A figure (shown inline in a notebook)

# %%
figure = run.plot(pair=("lift_m", "gripper"), out=work / "lift_gripper.svg")
print(figure)

# %% [markdown]
# ## The feature matrix for scikit-learn, and the study `dfr experiment` runs

# %%
matrix = ws.features("mira", features="summary")
X, y = matrix.to_numpy(), np.asarray(matrix.column("label"))
print("features:", X.shape)

results = ws.experiment("mira", features=["summary", "raw"], classifiers=["ridge"], reps=3)
print(results.to_pandas()[["method", "accuracy_mean", "accuracy_std"]])

# %% [markdown]
# ## DfrTransformer: dFr summaries inside a scikit-learn pipeline, on a 3-D array

# %%
from sklearn.linear_model import RidgeClassifierCV
from sklearn.model_selection import train_test_split
from sklearn.pipeline import make_pipeline

rng = np.random.default_rng(0)
t = np.linspace(0, 1, 40)
arrays, labels = [], []
for label, (a, b) in (("up", (0.3, 0.6)), ("down", (0.6, 0.3))):
    for _ in range(30):
        s0 = 1 / (1 + np.exp(-(t - a - rng.normal(0, 0.03)) * 30))  # rises at a
        s1 = 1 / (1 + np.exp(-(t - b - rng.normal(0, 0.03)) * 30))  # rises at b
        s2 = rng.normal(0, 1, 40).cumsum()  # a random walk
        arrays.append(np.stack([s0, s1, s2]) + rng.normal(0, 0.02, (3, 40)))
        labels.append(label)
X3, y3 = np.asarray(arrays), np.asarray(labels)
Xtr, Xte, ytr, yte = train_test_split(X3, y3, test_size=0.3, random_state=0, stratify=y3)
pipe = make_pipeline(dfr.DfrTransformer(timepoints=10, features="dfr"), RidgeClassifierCV())
pipe.fit(Xtr, ytr)
print("accuracy on held-out recordings:", pipe.score(Xte, yte))
