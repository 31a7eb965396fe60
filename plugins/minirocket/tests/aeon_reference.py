"""Writes aeon_reference.json: aeon's MiniRocket fitted on a small multivariate series set and
its features, so that `tests/aeon.rs` checks dfr's transform against aeon's with aeon's own
parameters (dilations, channel choices, biases). Run with aeon 1.6.0 (numpy 2):

    python aeon_reference.py
"""

import json

import numpy as np
from aeon.transformations.collection.convolution_based import MiniRocket

rng = np.random.default_rng(0)
n, channels, length = 6, 3, 40
t = np.arange(length)
X = np.stack(
    [
        np.stack([np.sin(t * (0.2 + 0.05 * c) + i) * (c + 1) + rng.normal(0, 0.3, length)
                  for c in range(channels)])
        for i in range(n)
    ]
).astype(np.float32)
mr = MiniRocket(n_kernels=84 * 5, random_state=1).fit(X)
features = mr.transform(X)
counts, indices, dilations, per_dilation, biases = mr.parameters
json.dump(
    {
        "aeon": __import__("aeon").__version__,
        "numpy": np.__version__,
        "X": X.astype(float).tolist(),
        "channel_counts": counts.tolist(),
        "channel_indices": indices.tolist(),
        "dilations": dilations.tolist(),
        "features_per_dilation": per_dilation.tolist(),
        "biases": biases.astype(float).tolist(),
        "features": features.astype(float).tolist(),
    },
    open("aeon_reference.json", "w"),
)
print(features.shape, dilations.tolist(), per_dilation.tolist())
