#!/usr/bin/env python3
"""Reference values of the marker filter (`evomotion::demos::filter`) from scipy.signal.

Writes tests/fixtures/filter/scipy_sosfiltfilt.json: for a few cutoffs and signals at 100 Hz, the
single-pass design `butter(2, fd, fs=100, output="sos")` with Winter's dual-pass correction
C = (2**0.5 - 1)**0.25 on the pre-warped frequency, fd = fs/pi * atan(tan(pi fc / fs) / C), its `sosfilt_zi`, and `sosfiltfilt(sos, x, padtype="even", padlen=len(x) - 1)`.
The Rust test `tests/it/demos_filter.rs` compares the crate's filter with these values; it needs no
Python. The input signals are stored in the fixture (a seeded reach-like path plus noise), so the
values do not depend on numpy's generator in the future.

Usage (once, in a throwaway venv):
  python3 -m venv /tmp/scipy-venv && /tmp/scipy-venv/bin/pip install scipy numpy
  /tmp/scipy-venv/bin/python scripts/oracle/scipy_filter.py
"""

import json
import os

import numpy as np
import scipy
from scipy import signal

RATE = 100.0
CORRECTION = (2.0**0.5 - 1.0) ** 0.25


def reach(n, seed, noise_mm):
    """A minimum-jerk reach of n samples (mm), plus white noise and 0.1 mm rounding."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n)
    path = 300.0 * (10 * s**3 - 15 * s**4 + 6 * s**5) + 40.0
    return np.round(path + noise_mm * rng.standard_normal(n), 1)


def main():
    cases = []
    signals = [
        ("reach 137 samples, 0.5 mm noise", reach(137, 1, 0.5)),
        ("reach 60 samples, 2 mm noise", reach(60, 2, 2.0)),
        ("short, 12 samples", reach(12, 3, 1.0)),
        ("white noise 200 samples", np.random.default_rng(4).standard_normal(200)),
    ]
    for cutoff in (4.0, 6.0, 8.0):
        design = RATE / np.pi * np.arctan(np.tan(np.pi * cutoff / RATE) / CORRECTION)
        sos = signal.butter(2, design, fs=RATE, output="sos")
        zi = signal.sosfilt_zi(sos)
        for name, x in signals:
            y = signal.sosfiltfilt(sos, x, padtype="even", padlen=len(x) - 1)
            cases.append(
                {
                    "name": name,
                    "cutoff_hz": cutoff,
                    "rate_hz": RATE,
                    "sos": sos[0].tolist(),
                    "zi": zi[0].tolist(),
                    "x": x.tolist(),
                    "y": y.tolist(),
                }
            )
    out = {
        "made_by": "scripts/oracle/scipy_filter.py",
        "scipy": scipy.__version__,
        "numpy": np.__version__,
        "note": "sos = butter(2, rate_hz/pi * atan(tan(pi cutoff_hz / rate_hz) / (2**0.5 - 1)**0.25), "
        "fs=rate_hz, output='sos')[0]; "
        "y = sosfiltfilt(sos, x, padtype='even', padlen=len(x) - 1)",
        "cases": cases,
    }
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.path.join(root, "tests", "fixtures", "filter", "scipy_sosfiltfilt.json")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    os.replace(tmp, path)
    print(path, len(cases), "cases")


if __name__ == "__main__":
    main()
