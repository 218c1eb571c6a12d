#!/usr/bin/env python3
"""The ProMP peer: DFKI movement_primitives' ProMP answering the reaches of an evomotion evaluation.

Input: a case export of `evomotion quality loso|holdout --cases-out CASES.json` (format
evomotion-quality-cases/1). For every case it trains `movement_primitives.promp.ProMP` (10 RBF
weights per joint by default) on the case's training set, the primitives the fold's database holds,
with the package's own EM learner (`ProMP.imitate`) on the 101 knots (normalised time s in [0, 1]);
then conditions it with the package's `condition_position` on the case's start posture q0 at s = 0
and on the final posture qf that generation chose at s = 1, and writes the conditioned mean
trajectory (`mean_trajectory`) on the same 101 knots. One ProMP is trained per distinct training set
(LOSO: one per fold) and conditioned per reach.

Velocities are not conditioned: movement_primitives 0.9.1's ProMP conditions on positions only
(`condition_position`, `via_points`); it has no derivative conditioning. The boundary velocities of
the answer are whatever the conditioned mean has (the demonstrations start and end near rest).

Output: a peer file (format evomotion-quality-peer/1) for `evomotion quality loso|holdout --peer
promp=FILE`, written atomically (temporary file in the same folder, then rename).

`--primitives-from OTHER_CASES.json` trains on the samples that another export holds under the same
ids (e.g. the human reaches behind an evolved snapshot's primitives), keeping this export's cases.

Run through scripts/promp_peer.sh, which makes the virtual environment with the pinned package.
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np
from movement_primitives import __version__ as mp_version
from movement_primitives.promp import ProMP

CASES_FORMAT = "evomotion-quality-cases/1"
PEER_FORMAT = "evomotion-quality-peer/1"


def load_cases(path):
    with open(path, encoding="utf-8") as f:
        export = json.load(f)
    if export.get("format") != CASES_FORMAT:
        sys.exit(f"{path}: format is {export.get('format')!r}, expected {CASES_FORMAT!r}")
    return export


def train(samples, n_weights):
    """A ProMP learned by the package's EM (`imitate`) from (n_demos, n_knots, n_dims) samples."""
    n_demos, n_knots, n_dims = samples.shape
    # the package normalises each time vector by its maximum in place: one fresh array per demo
    times = np.tile(np.linspace(0.0, 1.0, n_knots), (n_demos, 1))
    promp = ProMP(n_dims=n_dims, n_weights_per_dim=n_weights)
    promp.imitate(times, samples)
    return promp


# Variance of the conditioned positions, rad² (a 0.1 mrad standard deviation): the package's default
# of 0 inverts Psiᵀ Σ_w Psi alone, which is singular to rounding for a joint whose demonstrations all
# start (or end) at the same value but move on the way (an evolved database's waist), and its
# conditioned mean then swings by tens of radians. On the human database this changes the answers'
# distances by less than 0.01 mm.
OBSERVATION_VARIANCE = 1e-8
# Where the demonstrations' own spread at an end is as small as that variance (a robot whose every
# reach starts at one rest posture), the conditioned mean stops short of q0 or qf by up to a few
# mrad: the variance is then divided by 100 until the ends are within END_GAP (half the tolerance
# `evomotion quality` holds a peer's ends to), at most twice. The default robot's answers never need it.
END_GAP = 5e-4
SMALLER_VARIANCES = (1e-10, 1e-12)


def answer(promp, q0, qf, n_knots):
    """The mean of the ProMP conditioned on q0 at s = 0 and qf at s = 1, on n_knots knots, and the
    observation variance used."""
    for variance in (OBSERVATION_VARIANCE, *SMALLER_VARIANCES):
        y_cov = variance * np.eye(len(q0))
        conditioned = promp.condition_position(np.asarray(q0), y_cov=y_cov, t=0.0, t_max=1.0)
        conditioned = conditioned.condition_position(np.asarray(qf), y_cov=y_cov, t=1.0, t_max=1.0)
        path = conditioned.mean_trajectory(np.linspace(0.0, 1.0, n_knots))
        gap = max(np.max(np.abs(path[0] - q0)), np.max(np.abs(path[-1] - qf)))
        if gap <= END_GAP:
            break
    return path, variance


def write_atomic(path, document):
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".promp-", suffix=".json", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(document, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cases", help="case export of evomotion quality loso|holdout --cases-out")
    parser.add_argument("--out", required=True, help="peer file to write")
    parser.add_argument("--weights", type=int, default=10, help="RBF weights per joint (default 10)")
    parser.add_argument(
        "--primitives-from",
        help="train on the samples another case export holds under the same primitive ids",
    )
    args = parser.parse_args()

    export = load_cases(args.cases)
    n_knots = export["grid_samples"]
    source = load_cases(args.primitives_from) if args.primitives_from else export
    # training keys are ids (or FOLD/id); another export is looked up by the plain id
    samples_of = {p["id"]: np.asarray(p["samples"], dtype=float) for p in source["primitives"]}

    def samples(key):
        if key in samples_of:
            return samples_of[key]
        plain = key.split("/", 1)[-1]
        if plain in samples_of:
            return samples_of[plain]
        sys.exit(f"no samples for training primitive {key!r} in {args.primitives_from or args.cases}")

    trained = {}
    trajectories = []
    worst_end_gap = 0.0
    variances_used = set()
    for case in export["cases"]:
        key = tuple(case["training"])
        if key not in trained:
            demos = np.stack([samples(k) for k in key])
            if demos.shape[1] != n_knots:
                sys.exit(f"training samples have {demos.shape[1]} knots, expected {n_knots}")
            trained[key] = train(demos, args.weights)
        path, variance = answer(trained[key], case["q0"], case["qf"], n_knots)
        variances_used.add(variance)
        worst_end_gap = max(
            worst_end_gap,
            float(np.max(np.abs(path[0] - case["q0"]))),
            float(np.max(np.abs(path[-1] - case["qf"]))),
        )
        trajectories.append(
            {"subject": case["subject"], "primitive": case["primitive"], "samples": path.tolist()}
        )

    method = (
        f"movement_primitives {mp_version} ProMP, {args.weights} RBF weights per joint, EM "
        f"(imitate) on {'the samples of ' + args.primitives_from if args.primitives_from else 'the training primitives'}; "
        f"conditioned on positions q0 at s=0 and qf at s=1 with variance {', '.join(f'{v:g}' for v in sorted(variances_used, reverse=True))} rad² (no velocity conditioning)"
    )
    write_atomic(args.out, {"format": PEER_FORMAT, "method": method, "trajectories": trajectories})
    print(
        f"{len(trajectories)} reaches, {len(trained)} ProMPs trained; largest gap at the ends "
        f"{worst_end_gap:.2e} rad -> {args.out}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
