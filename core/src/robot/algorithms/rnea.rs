//! Inverse dynamics by the recursive Newton–Euler algorithm (Featherstone, *Rigid Body Dynamics
//! Algorithms*, §5.3), generic over the scalar so that one pass over [`Dual`] numbers yields τ and its
//! exact directional derivative.
//!
//! Forward pass (base → tip), in body coordinates: `v_i = X_i v_{i−1} + S_i q̇_i`,
//! `a_i = X_i a_{i−1} + S_i q̈_i + v_i ×ₘ S_i q̇_i`, `f_i = I_i a_i + v_i ×* I_i v_i`, with the base at
//! rest and accelerating by `−g` (gravity enters as a fictitious base acceleration). Backward pass
//! (tip → base): `τ_i = S_iᵀ f_i`, `f_{i−1} += X_iᵀ f_i`. O(n) per call, no allocation.
//!
//! A revolute joint whose frame is its parent's up to translation and whose axis is `±e_k` (every
//! joint of the default robot) takes a sparse step: its rotation is a plane rotation
//! ([`AxisTurn`]) with `(sin, cos)` from [`sin_cos_poly`](crate::robot::dual::sin_cos_poly), and the
//! products by the exact zeros and ones of the rotation and the axis are left out. Other joints take
//! the general step. [`rnea_many`] runs the same pass over four samples at once ([`Lanes4`]: the same
//! IEEE operations lane by lane), so its torques are bitwise those of [`rnea`].

use nalgebra::DMatrix;

use crate::robot::data::{RobotData, Scratch};
use crate::robot::dual::{Dual, LANES, Lanes4, Real};
use crate::robot::error::{RobotError, check_vec};
use crate::robot::model::{Body, RobotModel};
use crate::robot::spatial::{AxisTurn, Force, Motion, V3};

use super::kinematics::joint_transform;

/// Body `i`'s joint as an axis turn `(k, sign)` ([`Body::turn`]), `None` for the general step.
#[inline(always)]
fn turn_axis(body: &Body) -> Option<(usize, f64)> {
    body.turn
}

/// Body `i`'s origin in its parent's coordinates for an axis turn, `None` when the origins coincide.
#[inline(always)]
fn turn_translation<T: Real>(body: &Body) -> Option<V3<T>> {
    body.offset.then(|| V3::lift(body.placement.trans))
}

/// `f_i = I_i a_i + v_i ×* I_i v_i`.
#[inline(always)]
fn body_force<T: Real>(body: &Body, v: &Motion<T>, a: &Motion<T>) -> Force<T> {
    let h = body.inertia.apply(v);
    let ia = body.inertia.apply(a);
    let bias = v.cross_force(&h);
    Force {
        ang: ia.ang + bias.ang,
        lin: ia.lin + bias.lin,
    }
}

/// Forward step of body `i` whose joint is an axis turn about `sign · e_K`: the general step with
/// the products by the rotation's and the axis's exact zeros and ones left out.
#[inline(always)]
fn forward_turn<T: Real, const K: usize>(
    body: &Body,
    sign: f64,
    i: usize,
    s: &mut Scratch<T>,
    base_acc: &Motion<T>,
) {
    let (sin, cos) = s.q[i].sin_cos_poly();
    let turn = AxisTurn::<T, K> {
        sin: sin * sign,
        cos,
    };
    let trans = turn_translation(body);
    let (mut v, mut a) = if i == 0 {
        (Motion::default(), turn.motion_to_child(base_acc, trans))
    } else {
        (
            turn.motion_to_child(&s.vel[i - 1], trans),
            turn.motion_to_child(&s.acc[i - 1], trans),
        )
    };
    let (pi, pj) = AxisTurn::<T, K>::PLANE;
    // S q̇ and S q̈ are (sign · q̇) e_K and (sign · q̈) e_K
    let w = s.v[i] * sign;
    let mut ang = v.ang.to_array();
    ang[K] += w;
    v.ang = V3::from_array(ang);
    let mut acc_ang = a.ang.to_array();
    let (ci, cj) = AxisTurn::<T, K>::cross_axis(v.ang, w);
    acc_ang[K] += s.a[i] * sign;
    acc_ang[pi] += ci;
    acc_ang[pj] += cj;
    a.ang = V3::from_array(acc_ang);
    let mut acc_lin = a.lin.to_array();
    let (li, lj) = AxisTurn::<T, K>::cross_axis(v.lin, w);
    acc_lin[pi] += li;
    acc_lin[pj] += lj;
    a.lin = V3::from_array(acc_lin);
    s.force[i] = body_force(body, &v, &a);
    s.turn[i] = (turn.sin, turn.cos);
    s.vel[i] = v;
    s.acc[i] = a;
}

/// Forward step of body `i` for any joint.
#[inline(always)]
fn forward_general<T: Real>(body: &Body, i: usize, s: &mut Scratch<T>, base_acc: &Motion<T>) {
    let (rot, trans) = joint_transform(body, s.q[i]);
    let (mut v, mut a) = if i == 0 {
        (Motion::default(), base_acc.to_child(&rot, trans))
    } else {
        (
            s.vel[i - 1].to_child(&rot, trans),
            s.acc[i - 1].to_child(&rot, trans),
        )
    };
    let axis = body.axis;
    let sq = axis.times(s.v[i]);
    let sa = axis.times(s.a[i]);
    if body.prismatic {
        v.lin += sq;
        a.lin += sa + v.ang.cross(sq);
    } else {
        v.ang += sq;
        a.ang += sa + v.ang.cross(sq);
        a.lin += v.lin.cross(sq);
    }
    s.force[i] = body_force(body, &v, &a);
    s.rot[i] = rot;
    s.trans[i] = trans;
    s.vel[i] = v;
    s.acc[i] = a;
}

/// Body `i`'s force `f` in its parent's frame, for an axis turn about `e_K`.
#[inline(always)]
fn turn_force_to_parent<T: Real, const K: usize>(
    body: &Body,
    turn: (T, T),
    f: &Force<T>,
) -> Force<T> {
    let (sin, cos) = turn;
    AxisTurn::<T, K> { sin, cos }.force_to_parent(f, turn_translation(body))
}

/// One RNEA pass over `s.q`, `s.v`, `s.a`, writing `s.tau`. Joints that are axis turns (the default
/// robot's, every one) take the sparse step; the others the general one.
#[inline(always)]
pub(crate) fn rnea_pass<T: Real>(model: &RobotModel, s: &mut Scratch<T>) {
    let n = model.nv();
    let base_acc = Motion {
        ang: V3::zero(),
        lin: V3::lift(-model.gravity),
    };
    // forward pass: base → tip
    for i in 0..n {
        let body = &model.bodies[i];
        match turn_axis(body) {
            Some((0, sign)) => forward_turn::<T, 0>(body, sign, i, s, &base_acc),
            Some((1, sign)) => forward_turn::<T, 1>(body, sign, i, s, &base_acc),
            Some((_, sign)) => forward_turn::<T, 2>(body, sign, i, s, &base_acc),
            None => forward_general(body, i, s, &base_acc),
        }
    }
    // backward pass: tip → base
    for i in (0..n).rev() {
        let body = &model.bodies[i];
        let f = s.force[i];
        let fp = match turn_axis(body) {
            Some((k, sign)) => {
                s.tau[i] = f.ang.to_array()[k] * sign;
                match k {
                    _ if i == 0 => None,
                    0 => Some(turn_force_to_parent::<T, 0>(body, s.turn[i], &f)),
                    1 => Some(turn_force_to_parent::<T, 1>(body, s.turn[i], &f)),
                    _ => Some(turn_force_to_parent::<T, 2>(body, s.turn[i], &f)),
                }
            }
            None => {
                s.tau[i] = if body.prismatic {
                    f.lin.dot_f(body.axis)
                } else {
                    f.ang.dot_f(body.axis)
                };
                (i > 0).then(|| f.to_parent(&s.rot[i], s.trans[i]))
            }
        };
        if let Some(fp) = fp {
            let parent = &mut s.force[i - 1];
            parent.ang += fp.ang;
            parent.lin += fp.lin;
        }
    }
}

/// Joint torques (forces for prismatic joints) `τ = M(q)q̈ + C(q,q̇)q̇ + g(q)` that produce the
/// motion `(q, v = q̇, a = q̈)`, gravity included.
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad input.
///
/// ```
/// use evomotion_core::robot::{RobotModel, rnea, gravity_torques};
/// let model = RobotModel::default_robot();
/// let mut data = model.make_data();
/// let q = [0.1, 0.5, 0.2, -0.3, 1.0, 0.2, 0.1];
/// let tau = rnea(&model, &mut data, &q, &[0.0; 7], &[0.0; 7]).unwrap().to_vec();
/// assert_eq!(tau, gravity_torques(&model, &mut data, &q).unwrap());
/// ```
pub fn rnea<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    q: &[f64],
    v: &[f64],
    a: &[f64],
) -> Result<&'d [f64], RobotError> {
    let n = model.nv();
    check_vec("q", q, n)?;
    check_vec("v", v, n)?;
    check_vec("a", a, n)?;
    let s = &mut data.real;
    s.q.copy_from_slice(q);
    s.v.copy_from_slice(v);
    s.a.copy_from_slice(a);
    rnea_pass(model, s);
    Ok(&data.real.tau)
}

/// Inverse dynamics of many samples at once: `tau` receives, for every sample, bitwise the torques
/// [`rnea`] gives for that sample alone.
///
/// Layout: sample-major flat slices, sample `s` of joint `j` at index `s * nv + j`. `q`, `v`, `a` and
/// `tau` have the same length, a multiple of `nv`; the sample count is that length over `nv` (0 is
/// allowed: nothing is computed). Samples go through the pass four at a time (one lane each, the same
/// IEEE operations in the same order as [`rnea`]); of the last `count % 4`, a single one takes the
/// scalar pass, two or three share one more four-lane pass.
/// Allocates nothing; `data`'s single-sample results are overwritten.
///
/// # Errors
/// [`RobotError::Dimension`] if `q`'s length is not a multiple of `nv` (`expected` is the nearest
/// multiple, at least `nv`) or `v`, `a` or `tau` differs in length from `q` (`expected` is `q`'s
/// length); [`RobotError::NonFinite`] for NaN or an infinity in `q`, `v` or `a`, whose `index` is the
/// flat index `s * nv + j` of the first bad entry. `tau` is untouched on error.
///
/// ```
/// use evomotion_core::robot::{RobotModel, rnea, rnea_many};
/// let model = RobotModel::default_robot();
/// let mut data = model.make_data();
/// let q: Vec<f64> = (0..14).map(|i| 0.05 * i as f64).collect();
/// let (v, a) = (vec![0.3; 14], vec![-1.0; 14]);
/// let mut tau = vec![0.0; 14];
/// rnea_many(&model, &mut data, &q, &v, &a, &mut tau).unwrap();
/// let second = rnea(&model, &mut data, &q[7..], &v[7..], &a[7..]).unwrap();
/// assert_eq!(&tau[7..], second);
/// ```
pub fn rnea_many(
    model: &RobotModel,
    data: &mut RobotData,
    q: &[f64],
    v: &[f64],
    a: &[f64],
    tau: &mut [f64],
) -> Result<(), RobotError> {
    let n = model.nv();
    let len = q.len();
    if n == 0 || !len.is_multiple_of(n) {
        return Err(RobotError::Dimension {
            name: "q",
            expected: (len + n / 2).checked_div(n).unwrap_or(0).max(1) * n,
            got: len,
        });
    }
    check_vec("q", q, len)?;
    check_vec("v", v, len)?;
    check_vec("a", a, len)?;
    if tau.len() != len {
        return Err(RobotError::Dimension {
            name: "tau",
            expected: len,
            got: tau.len(),
        });
    }
    let count = len / n;
    let rest = count % LANES;
    // two or three left over share one more four-lane pass, the spare lanes repeating the last
    // sample: it costs less than two or three scalar passes (benches/README.md); one stays scalar
    let lane_samples = if rest >= TAIL_LANES_FROM {
        count
    } else {
        count - rest
    };
    let lanes = &mut data.lanes;
    for first in (0..lane_samples).step_by(LANES) {
        // lane k of joint j is sample (first + k), joint j
        let in_pass = (lane_samples - first).min(LANES);
        let at = first * n;
        if in_pass == LANES {
            // a full pass (all but at most the last): four whole samples, read without the
            // padding's index arithmetic
            let block = at..at + LANES * n;
            gather_full(&q[block.clone()], n, &mut lanes.q);
            gather_full(&v[block.clone()], n, &mut lanes.v);
            gather_full(&a[block], n, &mut lanes.a);
        } else {
            for j in 0..n {
                lanes.q[j] = gather(&q[at..], n, j, in_pass);
                lanes.v[j] = gather(&v[at..], n, j, in_pass);
                lanes.a[j] = gather(&a[at..], n, j, in_pass);
            }
        }
        rnea_pass(model, lanes);
        scatter(&lanes.tau, n, &mut tau[at..at + in_pass * n]);
    }
    if lane_samples < count {
        let at = lane_samples * n;
        let real = &mut data.real;
        real.q.copy_from_slice(&q[at..]);
        real.v.copy_from_slice(&v[at..]);
        real.a.copy_from_slice(&a[at..]);
        rnea_pass(model, real);
        tau[at..].copy_from_slice(&real.tau);
    }
    Ok(())
}

/// From this many samples left over (count % 4), they share one padded four-lane pass instead of
/// one scalar pass each: a lane pass costs about two scalar passes.
const TAIL_LANES_FROM: usize = 2;

/// Joint `j` of the first `count` (1..=4) samples of a sample-major block of `count · n` values, in
/// lanes `0..count`; the spare lanes repeat the last sample (any finite state would do: lanes are
/// independent).
#[inline(always)]
fn gather(block: &[f64], n: usize, j: usize, count: usize) -> Lanes4 {
    Lanes4(std::array::from_fn(|k| block[k.min(count - 1) * n + j]))
}

/// Every joint of four whole samples (a sample-major block of `4 · n` values) into `out`, one
/// `Lanes4` per joint, lane `k` holding sample `k`.
#[inline(always)]
fn gather_full(block: &[f64], n: usize, out: &mut [Lanes4]) {
    let (s0, rest) = block.split_at(n);
    let (s1, rest) = rest.split_at(n);
    let (s2, s3) = rest.split_at(n);
    for ((((lane, &x0), &x1), &x2), &x3) in out.iter_mut().zip(s0).zip(s1).zip(s2).zip(s3) {
        *lane = Lanes4([x0, x1, x2, x3]);
    }
}

/// Writes lane `k` of `tau` (one `Lanes4` per joint) to sample `k` of the sample-major `out`, for
/// as many samples as `out` holds (at most four).
#[inline(always)]
fn scatter(tau: &[Lanes4], n: usize, out: &mut [f64]) {
    for (k, sample) in out.chunks_exact_mut(n).enumerate() {
        for (t, x) in sample.iter_mut().zip(tau) {
            *t = x.0[k];
        }
    }
}

/// τ and its exact directional derivative `δτ = ∂τ/∂q·dq + ∂τ/∂q̇·dv + ∂τ/∂q̈·da` in one
/// dual-number pass. Returns `(τ, δτ)`.
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad input.
#[expect(
    clippy::too_many_arguments,
    reason = "the API spells out the state and its direction"
)]
pub fn rnea_derivative<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    q: &[f64],
    v: &[f64],
    a: &[f64],
    dq: &[f64],
    dv: &[f64],
    da: &[f64],
) -> Result<(&'d [f64], &'d [f64]), RobotError> {
    let n = model.nv();
    check_vec("q", q, n)?;
    check_vec("v", v, n)?;
    check_vec("a", a, n)?;
    check_vec("dq", dq, n)?;
    check_vec("dv", dv, n)?;
    check_vec("da", da, n)?;
    let s = &mut data.dual;
    for i in 0..n {
        s.q[i] = Dual::new(q[i], dq[i]);
        s.v[i] = Dual::new(v[i], dv[i]);
        s.a[i] = Dual::new(a[i], da[i]);
    }
    rnea_pass(model, s);
    for i in 0..n {
        data.tau[i] = s.tau[i].re;
        data.dtau[i] = s.tau[i].eps;
    }
    Ok((&data.tau, &data.dtau))
}

/// `τ = rnea(q, q̇, q̈)` and its partial derivatives `∂τ/∂q` and `∂τ/∂q̇` (nv × nv; column `j` is the
/// derivative along joint `j`) in closed form (`partials.rs`: one O(n²) pass in base coordinates).
/// They agree with the 2·nv [`rnea_derivative`] passes along the unit directions to round-off
/// (the test holds them to 1e-11 of each column's largest entry), and τ with [`rnea`]. For the
/// 7-joint arm 2.7 µs against 7.9 µs for the dual-number directions in two passes of eight
/// (`cargo bench --bench dynamics -- rnea_partials`, benches/README.md).
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad input, or matrices that are
/// not nv × nv.
pub fn rnea_partials<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    q: &[f64],
    v: &[f64],
    a: &[f64],
    dtau_dq: &mut DMatrix<f64>,
    dtau_dv: &mut DMatrix<f64>,
) -> Result<&'d [f64], RobotError> {
    let n = model.nv();
    check_vec("q", q, n)?;
    check_vec("v", v, n)?;
    check_vec("a", a, n)?;
    for (name, m) in [("dtau_dq", &*dtau_dq), ("dtau_dv", &*dtau_dv)] {
        if m.shape() != (n, n) {
            return Err(RobotError::Dimension {
                name,
                expected: n,
                got: if m.nrows() == n { m.ncols() } else { m.nrows() },
            });
        }
    }
    super::partials::partials(model, data, q, v, a, dtau_dq, dtau_dv);
    Ok(&data.tau)
}

/// Gravity torques `g(q) = rnea(q, 0, 0)`: the torques that hold the chain still at `q`.
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad `q`.
pub fn gravity_torques<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    q: &[f64],
) -> Result<&'d [f64], RobotError> {
    check_vec("q", q, model.nv())?;
    let s = &mut data.real;
    s.q.copy_from_slice(q);
    s.v.fill(0.0);
    s.a.fill(0.0);
    rnea_pass(model, s);
    Ok(&data.real.tau)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/robots");

    /// The default robot (axis-aligned revolute joints), the mixed chain (a prismatic joint, tilted
    /// and non-unit axes, rpy placements) and the humanoid chain.
    fn chains() -> Vec<RobotModel> {
        let fixture = |file: &str, base: &str, tip: &str| {
            RobotModel::from_urdf_file(&std::path::Path::new(FIXTURES).join(file), base, tip)
                .expect("fixture loads")
        };
        vec![
            RobotModel::default_robot(),
            fixture("mixed_chain.urdf", "base", "tool"),
            fixture("humanoid_upper.urdf", "torso", "l_hand"),
        ]
    }

    /// `count` random samples within the joint limits (continuous joints within ±3 rad), flat.
    fn random_samples(model: &RobotModel, count: usize, rng: &mut StdRng) -> [Vec<f64>; 3] {
        let n = model.nv();
        let mut q = Vec::with_capacity(count * n);
        for _ in 0..count {
            for j in 0..n {
                let lo = model.lower_limits()[j].max(-3.0);
                let hi = model.upper_limits()[j].min(3.0);
                q.push(rng.random_range(lo..=hi));
            }
        }
        let v = (0..count * n)
            .map(|_| rng.random_range(-3.0..=3.0))
            .collect();
        let a = (0..count * n)
            .map(|_| rng.random_range(-10.0..=10.0))
            .collect();
        [q, v, a]
    }

    #[test]
    fn rnea_many_is_bitwise_rnea_of_each_sample() {
        let mut rng = StdRng::seed_from_u64(6);
        for model in chains() {
            let n = model.nv();
            let mut data = model.make_data();
            for count in (0..=9).chain([101]) {
                let [q, v, a] = random_samples(&model, count, &mut rng);
                let mut tau = vec![f64::NAN; count * n];
                rnea_many(&model, &mut data, &q, &v, &a, &mut tau).unwrap();
                for s in 0..count {
                    let r = s * n..(s + 1) * n;
                    let one = rnea(
                        &model,
                        &mut data,
                        &q[r.clone()],
                        &v[r.clone()],
                        &a[r.clone()],
                    )
                    .unwrap();
                    for j in 0..n {
                        assert_eq!(
                            tau[s * n + j].to_bits(),
                            one[j].to_bits(),
                            "{}: count {count}, sample {s}, joint {j}: {} vs {}",
                            model.robot_name(),
                            tau[s * n + j],
                            one[j]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn rnea_many_samples_do_not_leak_into_each_other() {
        // the same sample in every position of a batch gives the same torques wherever it sits
        let model = RobotModel::default_robot();
        let n = model.nv();
        let mut data = model.make_data();
        let mut rng = StdRng::seed_from_u64(7);
        let [q, v, a] = random_samples(&model, 9, &mut rng);
        let mut tau = vec![0.0; 9 * n];
        rnea_many(&model, &mut data, &q, &v, &a, &mut tau).unwrap();
        for s in 0..9 {
            let (mut q2, mut v2, mut a2) = (q.clone(), v.clone(), a.clone());
            for x in [&mut q2, &mut v2, &mut a2] {
                // move sample s to position 8 - s
                let t = s * n..(s + 1) * n;
                let row: Vec<f64> = x[t].to_vec();
                x[(8 - s) * n..(9 - s) * n].copy_from_slice(&row);
            }
            let mut tau2 = vec![0.0; 9 * n];
            rnea_many(&model, &mut data, &q2, &v2, &a2, &mut tau2).unwrap();
            assert_eq!(tau[s * n..(s + 1) * n], tau2[(8 - s) * n..(9 - s) * n]);
        }
    }

    #[test]
    fn rnea_partials_agree_with_the_dual_number_directional_derivatives() {
        let mut rng = StdRng::seed_from_u64(9);
        // the default robot (axis turns), the mixed chain (a prismatic joint, tilted and non-unit
        // axes, rpy placements) and the humanoid chain (more joints)
        for model in chains() {
            let n = model.nv();
            let mut data = model.make_data();
            let [q, v, a] = random_samples(&model, 16, &mut rng);
            let (mut dq_partials, mut dv_partials) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
            let close = |x: &[f64], y: &[f64], what: &str| {
                let scale = y.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
                for (i, (x, y)) in x.iter().zip(y).enumerate() {
                    assert!(
                        (x - y).abs() <= 1e-11 * scale,
                        "{what}, row {i}: {x} vs {y}"
                    );
                }
            };
            for s in 0..16 {
                let at = |x: &[f64]| x[s * n..(s + 1) * n].to_vec();
                let (q, v, a) = (at(&q), at(&v), at(&a));
                let tau = rnea_partials(
                    &model,
                    &mut data,
                    &q,
                    &v,
                    &a,
                    &mut dq_partials,
                    &mut dv_partials,
                )
                .unwrap()
                .to_vec();
                let zero = vec![0.0; n];
                for j in 0..n {
                    let mut unit = zero.clone();
                    unit[j] = 1.0;
                    let (t, dq) =
                        rnea_derivative(&model, &mut data, &q, &v, &a, &unit, &zero, &zero)
                            .unwrap();
                    close(&tau, t, "τ");
                    close(dq_partials.column(j).as_slice(), dq, &format!("∂τ/∂q_{j}"));
                    let (_, dv) =
                        rnea_derivative(&model, &mut data, &q, &v, &a, &zero, &unit, &zero)
                            .unwrap();
                    close(dv_partials.column(j).as_slice(), dv, &format!("∂τ/∂q̇_{j}"));
                }
            }
        }
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let x = vec![0.0; 7];
        let err = rnea_partials(
            &model,
            &mut data,
            &x,
            &x,
            &x,
            &mut DMatrix::zeros(7, 6),
            &mut DMatrix::zeros(7, 7),
        )
        .unwrap_err();
        assert!(err.to_string().contains("dtau_dq"), "{err}");
    }

    #[test]
    fn rnea_many_of_rest_states_is_gravity_torques() {
        let model = RobotModel::default_robot();
        let n = model.nv();
        let mut data = model.make_data();
        let mut rng = StdRng::seed_from_u64(8);
        let [q, _, _] = random_samples(&model, 5, &mut rng);
        let zero = vec![0.0; 5 * n];
        let mut tau = vec![0.0; 5 * n];
        rnea_many(&model, &mut data, &q, &zero, &zero, &mut tau).unwrap();
        for s in 0..5 {
            let g = gravity_torques(&model, &mut data, &q[s * n..(s + 1) * n]).unwrap();
            assert_eq!(&tau[s * n..(s + 1) * n], g);
            assert!(
                g.iter().any(|x| x.abs() > 0.1),
                "gravity loads the arm: {g:?}"
            );
        }
    }

    #[test]
    fn rnea_many_rejects_bad_lengths_naming_the_argument() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let ok = vec![0.1; 14];
        let mut tau = vec![0.0; 14];
        let err = rnea_many(
            &model,
            &mut data,
            &ok[..13],
            &ok[..13],
            &ok[..13],
            &mut tau[..13],
        );
        assert_eq!(
            err,
            Err(RobotError::Dimension {
                name: "q",
                expected: 14,
                got: 13
            })
        );
        let err = rnea_many(
            &model,
            &mut data,
            &ok[..3],
            &ok[..3],
            &ok[..3],
            &mut tau[..3],
        );
        assert_eq!(
            err,
            Err(RobotError::Dimension {
                name: "q",
                expected: 7,
                got: 3
            })
        );
        for (name, got) in [("v", 7), ("a", 13)] {
            let short = &ok[..got];
            let (v, a) = if name == "v" {
                (short, &ok[..])
            } else {
                (&ok[..], short)
            };
            assert_eq!(
                rnea_many(&model, &mut data, &ok, v, a, &mut tau),
                Err(RobotError::Dimension {
                    name,
                    expected: 14,
                    got
                })
            );
        }
        let mut long = vec![0.0; 21];
        assert_eq!(
            rnea_many(&model, &mut data, &ok, &ok, &ok, &mut long),
            Err(RobotError::Dimension {
                name: "tau",
                expected: 14,
                got: 21
            })
        );
        assert!(long.iter().all(|&x| x == 0.0), "tau untouched on error");
        assert_eq!(rnea_many(&model, &mut data, &[], &[], &[], &mut []), Ok(()));
    }

    #[test]
    fn rnea_many_rejects_non_finite_input_at_its_flat_index() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let ok = vec![0.1; 35];
        let mut tau = vec![0.0; 35];
        for (name, index, bad) in [
            ("q", 30, f64::NAN),
            ("v", 9, f64::INFINITY),
            ("a", 0, f64::NEG_INFINITY),
        ] {
            let mut x = ok.clone();
            x[index] = bad;
            let (q, v, a) = match name {
                "q" => (&x, &ok, &ok),
                "v" => (&ok, &x, &ok),
                _ => (&ok, &ok, &x),
            };
            let err = rnea_many(&model, &mut data, q, v, a, &mut tau).unwrap_err();
            assert_eq!(err, RobotError::NonFinite { name, index });
            // sample 4, joint 2 for q: the message names the flat index
            assert_eq!(err.to_string(), format!("{name}[{index}] is not finite"));
        }
        assert!(tau.iter().all(|&x| x == 0.0), "tau untouched on error");
    }
}
