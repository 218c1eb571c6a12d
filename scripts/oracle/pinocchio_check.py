#!/usr/bin/env python3
"""Independent oracle for `evomotion robot fk|id`: compares our CLI with Pinocchio.

For each chain (real robots from example-robot-data, our own test URDFs in tests/fixtures/robots/, and
the public robots shipped under robots/, each on the chain the product uses), draws seeded random states, runs `evomotion robot fk` and `evomotion robot id`
on them, computes the same with Pinocchio and asserts relative agreement <= 1e-9
(max |ours - pinocchio| <= 1e-9 * max(1, max |pinocchio|) per state).

Pinocchio set-up: the full URDF model (fixed base, mimic joints as ordinary joints), every joint not on
the base->tip path locked at zero with `buildReducedModel`, gravity 9.81 m/s^2 along -z of the *base
link* frame (rotated into Pinocchio's world), tip position expressed in the base link frame.

Usage:
  python3 -m venv /tmp/oracle-venv && /tmp/oracle-venv/bin/pip install pin example-robot-data
  cargo build && /tmp/oracle-venv/bin/python scripts/oracle/pinocchio_check.py \
      --bin $CARGO_TARGET_DIR/debug/evomotion [--write-goldens]

--write-goldens writes tests/fixtures/robots/golden_<name>.json for our own URDFs and the shipped robots
(Pinocchio's values, which `tests/it/robot_golden.rs` checks our library against without Python).
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import pinocchio as pin

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FIXTURES = os.path.join(REPO, "tests", "fixtures", "robots")
TOL = 1e-9


def robots_dir():
    """Where example-robot-data installed its robots (cmeel prefix)."""
    if os.environ.get("EXAMPLE_ROBOT_DATA_DIR"):
        return os.environ["EXAMPLE_ROBOT_DATA_DIR"]
    base = os.path.dirname(pin.__file__)
    for up in range(1, 7):
        cand = os.path.join(base, *[".."] * up, "share", "example-robot-data", "robots")
        if os.path.isdir(cand):
            return os.path.normpath(cand)
    hits = glob.glob(os.path.join(sys.prefix, "**", "example-robot-data", "robots"), recursive=True)
    if hits:
        return hits[0]
    raise SystemExit("example-robot-data robots not found; set EXAMPLE_ROBOT_DATA_DIR")


def chains():
    r = robots_dir()
    third_party = [
        ("erd_panda", os.path.join(r, "panda_description/urdf/panda.urdf"), "panda_link0", "panda_hand"),
        ("erd_ur5", os.path.join(r, "ur_description/urdf/ur5_robot.urdf"), "base_link", "tool0"),
        ("kinova_j2s6s200", os.path.join(r, "kinova_description/robots/kinova.urdf"),
         "j2s6s200_link_base", "j2s6s200_end_effector"),
        ("talos_left_arm", os.path.join(r, "talos_data/robots/talos_full_v2.urdf"),
         "torso_2_link", "gripper_left_base_link"),
        ("romeo_left_arm", os.path.join(r, "romeo_description/urdf/romeo_small.urdf"), "torso", "l_wrist"),
    ]
    ours = [
        ("mahru_like_arm", os.path.join(REPO, "robots/mahru_like_arm.urdf"), "base_link", "r_fingertip"),
        ("mixed_chain", os.path.join(FIXTURES, "mixed_chain.urdf"), "base", "tool"),
        ("humanoid_upper", os.path.join(FIXTURES, "humanoid_upper.urdf"), "torso", "l_hand"),
        ("planar_two_link", os.path.join(FIXTURES, "planar_two_link.urdf"), "base", "tip"),
    ]
    # the public robots shipped under robots/ (copies with robots/<dir>/SOURCE.md), on the chains the
    # product uses; listed after `ours` so that the seeds (seed + position) of the goldens above stay
    shipped = [
        ("panda", os.path.join(REPO, "robots/panda/panda.urdf"), "panda_link0", "panda_hand_tcp"),
        ("ur5", os.path.join(REPO, "robots/ur5/ur5.urdf"), "base_link", "tool0"),
        ("talos_right_arm", os.path.join(REPO, "robots/talos/talos.urdf"), "torso_2_link",
         "gripper_right_base_link"),
        ("icub_right_arm", os.path.join(REPO, "robots/icub/icub.urdf"), "root_link", "r_gripper"),
        ("kuka_iiwa", os.path.join(REPO, "robots/kuka_iiwa/kuka_iiwa.urdf"), "lbr_iiwa_link_0",
         "lbr_iiwa_link_7"),
    ]
    return ([(n, p, b, t, False) for n, p, b, t in third_party] + [(n, p, b, t, True) for n, p, b, t in ours]
            + [(n, p, b, t, True) for n, p, b, t in shipped])


def reduced_chain(path, base, tip):
    """Pinocchio model of the base->tip chain, other joints locked at zero; plus base pose and tip frame."""
    full = pin.buildModelFromUrdf(path)
    fb = full.getFrameId(base, pin.BODY)
    ft = full.getFrameId(tip, pin.BODY)
    if fb >= len(full.frames) or ft >= len(full.frames):
        raise SystemExit(f"{path}: base or tip frame not found")
    jb = full.frames[fb].parentJoint
    chain = []
    j = full.frames[ft].parentJoint
    while j != jb:
        if j == 0:
            raise SystemExit(f"{path}: {tip} is not below {base}")
        chain.append(j)
        j = full.parents[j]
    chain.reverse()
    lock = [j for j in range(1, full.njoints) if j not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    names = [model.names[j] for j in range(1, model.njoints)]
    expected = [full.names[j] for j in chain]
    assert names == expected, (names, expected)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    o_m_b = data.oMf[model.getFrameId(base, pin.BODY)].copy()
    model.gravity.linear = o_m_b.rotation @ np.array([0.0, 0.0, -9.81])
    model.gravity.angular = np.zeros(3)
    return model, data, o_m_b, model.getFrameId(tip, pin.BODY), names


def to_pin_q(model, q):
    """Our one-angle-per-joint q to Pinocchio's q (continuous joints are (cos, sin))."""
    out = []
    for j in range(1, model.njoints):
        x = q[j - 1]
        if model.joints[j].nq == 2:
            out += [np.cos(x), np.sin(x)]
        else:
            out.append(x)
    return np.array(out)


def draw_states(model, rng, count):
    states = []
    n = model.nv
    lo = np.maximum(model.lowerPositionLimit, -np.pi)
    hi = np.minimum(model.upperPositionLimit, np.pi)
    # continuous joints (nq = 2) have cos/sin bounds; map per joint
    qlo, qhi = [], []
    for j in range(1, model.njoints):
        i = model.joints[j].idx_q
        if model.joints[j].nq == 2:
            qlo.append(-np.pi)
            qhi.append(np.pi)
        else:
            qlo.append(lo[i] if np.isfinite(lo[i]) else -np.pi)
            qhi.append(hi[i] if np.isfinite(hi[i]) else np.pi)
    for _ in range(count):
        q = rng.uniform(qlo, qhi)
        states.append({"q": q.tolist(), "qd": rng.uniform(-2, 2, n).tolist(), "qdd": rng.uniform(-5, 5, n).tolist()})
    return states


def run_cli(binary, sub, path, base, tip, states):
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump({"states": states}, f)
        name = f.name
    try:
        out = subprocess.run([binary, "robot", sub, "--urdf", path, "--base", base, "--tip", tip, "--input", name],
                             check=True, capture_output=True, text=True).stdout
    finally:
        os.unlink(name)
    return json.loads(out)


def rel_err(ours, ref):
    ours, ref = np.asarray(ours), np.asarray(ref)
    return float(np.max(np.abs(ours - ref)) / max(1.0, float(np.max(np.abs(ref)))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target")),
                                                  "debug", "evomotion"))
    ap.add_argument("--states", type=int, default=50)
    ap.add_argument("--seed", type=int, default=20261213)
    ap.add_argument("--write-goldens", action="store_true")
    args = ap.parse_args()
    print(f"pinocchio {pin.__version__}, {args.states} states per chain, seed {args.seed}, tolerance {TOL}")
    failed = False
    for k, (name, path, base, tip, own) in enumerate(chains()):
        model, data, o_m_b, tip_id, names = reduced_chain(path, base, tip)
        rng = np.random.default_rng(args.seed + k)
        states = draw_states(model, rng, args.states)
        fk = run_cli(args.bin, "fk", path, base, tip, states)
        idr = run_cli(args.bin, "id", path, base, tip, states)
        assert fk["joint_names"] == names, (fk["joint_names"], names)
        assert idr["joint_names"] == names
        pin_tips, pin_taus = [], []
        fk_err = id_err = fk_abs = id_abs = 0.0
        for s, p_ours, t_ours in zip(states, fk["tip_positions"], idr["torques"]):
            q = to_pin_q(model, s["q"])
            pin.framesForwardKinematics(model, data, q)
            p = (o_m_b.inverse() * data.oMf[tip_id]).translation
            tau = pin.rnea(model, data, q, np.array(s["qd"]), np.array(s["qdd"]))
            pin_tips.append(p.tolist())
            pin_taus.append(tau.tolist())
            fk_err = max(fk_err, rel_err(p_ours, p))
            id_err = max(id_err, rel_err(t_ours, tau))
            fk_abs = max(fk_abs, float(np.max(np.abs(np.asarray(p_ours) - p))))
            id_abs = max(id_abs, float(np.max(np.abs(np.asarray(t_ours) - tau))))
        ok = fk_err <= TOL and id_err <= TOL
        failed |= not ok
        print(f"{'ok  ' if ok else 'FAIL'} {name:18s} nv={model.nv} {base} -> {tip}: "
              f"max rel err fk {fk_err:.2e}, id {id_err:.2e} (abs {fk_abs:.2e} m, {id_abs:.2e} N·m)")
        if own and args.write_goldens:
            golden = {
                "provenance": f"Pinocchio {pin.__version__} (pip package `pin`) via "
                              f"scripts/oracle/pinocchio_check.py --write-goldens --states {args.states} "
                              f"--seed {args.seed}; buildModelFromUrdf + buildReducedModel (joints off the "
                              f"path locked at 0), gravity 9.81 along -z of the base link, tip in the base frame",
                "urdf": os.path.relpath(path, REPO),
                "base": base,
                "tip": tip,
                "joint_names": names,
                "states": states,
                "tip_positions": pin_tips,
                "torques": pin_taus,
            }
            with open(os.path.join(FIXTURES, f"golden_{name}.json"), "w") as f:
                json.dump(golden, f, indent=1)
                f.write("\n")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
