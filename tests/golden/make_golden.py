#!/usr/bin/env python3
"""Reference values for crates/pattern's metrics, from scipy and fdasrsf.

Writes metrics_golden.json beside this script: for each case the input arrays and the
reference outputs, so the Rust tests (crates/pattern/tests/golden.rs) need no Python.

    python3 -m venv /tmp/golden-venv
    /tmp/golden-venv/bin/pip install scipy numpy fdasrsf
    /tmp/golden-venv/bin/python tests/golden/make_golden.py

Not run in CI; re-run it when a case is added and commit the JSON.
"""

import json
import os
import warnings

import numpy as np
import scipy
import scipy.signal
import fdasrsf
from fdasrsf import time_warping, utility_functions

rng = np.random.RandomState(20261214)


def curvature_like(n, length_m, shift=0.0, scale=1.0, noise=0.0):
    """A curvature signal of a decaying wave: kappa(S) per metre, sampled at n points."""
    s = np.linspace(0.0, length_m, n)
    lam = length_m / 4.0
    k = scale * 300.0 * np.exp(-(s - shift) / (length_m / 2.0)) * np.sin(2 * np.pi * (s - shift) / lam)
    k = k + 40.0 * np.cos(2 * np.pi * s / (length_m / 9.0)) * scale
    if noise:
        k = k + noise * rng.standard_normal(n)
    return s, k


coherence_cases = []
for name, n, nperseg, fs, shift, noise in [
    ("wave_1024_seg256", 1024, 256, 1024 / 0.08, 0.002, 30.0),
    ("wave_1000_seg256_uneven", 1000, 256, 1000 / 0.08, 0.001, 60.0),
    ("wave_2000_seg128", 2000, 128, 2000 / 0.1, 0.004, 10.0),
    ("short_200_seg256_shrinks", 200, 256, 200 / 0.05, 0.0005, 20.0),
    ("odd_777_seg65", 777, 65, 777 / 0.07, 0.003, 40.0),
]:
    s, x = curvature_like(n, n / fs, noise=0.0)
    _, y = curvature_like(n, n / fs, shift=shift, scale=0.8, noise=noise)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f, c = scipy.signal.coherence(x, y, fs=fs, nperseg=nperseg)
    coherence_cases.append(
        {
            "name": name,
            "fs_per_m": fs,
            "nperseg": nperseg,
            "x": x.tolist(),
            "y": y.tolist(),
            "frequency_per_m": f.tolist(),
            "value": c.tolist(),
        }
    )

srvf_cases = []
for name, m, length, shift, scale, noise in [
    ("shifted_wave_101", 101, 0.08, 0.004, 0.9, 0.0),
    ("shifted_wave_201", 201, 0.08, 0.006, 1.1, 0.0),
    ("noisy_wave_151", 151, 0.06, 0.003, 0.8, 15.0),
    ("identical_81", 81, 0.05, 0.0, 1.0, 0.0),
    ("different_shapes_121", 121, 0.1, 0.02, 0.5, 30.0),
]:
    t, f1 = curvature_like(m, length)
    _, f2 = curvature_like(m, length, shift=shift, scale=scale, noise=noise)
    if name.startswith("different"):
        f2 = f2 + 200.0 * np.sin(2 * np.pi * t / length * 1.5)
    f2n, gam, q2n = time_warping.pairwise_align_functions(f1, f2, t)
    dy, dx = utility_functions.elastic_distance(f1, f2, t)
    srvf_cases.append(
        {
            "name": name,
            "time": t.tolist(),
            "f1": f1.tolist(),
            "f2": f2.tolist(),
            "gamma": gam.tolist(),
            "aligned": f2n.tolist(),
            "amplitude_distance": float(dy),
            "phase_distance": float(dx),
        }
    )

out = {
    "generator": "tests/golden/make_golden.py",
    "scipy": scipy.__version__,
    "numpy": np.__version__,
    "fdasrsf": getattr(fdasrsf, "__version__", "2.7.3"),
    "coherence": coherence_cases,
    "srvf": srvf_cases,
}
path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "metrics_golden.json")
with open(path, "w") as fh:
    json.dump(out, fh, indent=None, separators=(",", ":"))
    fh.write("\n")
print("wrote", path, "with", len(coherence_cases), "coherence and", len(srvf_cases), "srvf cases")
for c in srvf_cases:
    print(c["name"], c["amplitude_distance"], c["phase_distance"])
