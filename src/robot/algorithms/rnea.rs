//! Inverse dynamics by the recursive Newton–Euler algorithm (Featherstone, *Rigid Body Dynamics
//! Algorithms*, §5.3), generic over the scalar so that one pass over [`Dual`] numbers yields τ and its
//! exact directional derivative.
//!
//! Forward pass (base → tip), in body coordinates: `v_i = X_i v_{i−1} + S_i q̇_i`,
//! `a_i = X_i a_{i−1} + S_i q̈_i + v_i ×ₘ S_i q̇_i`, `f_i = I_i a_i + v_i ×* I_i v_i`, with the base at
//! rest and accelerating by `−g` (gravity enters as a fictitious base acceleration). Backward pass
//! (tip → base): `τ_i = S_iᵀ f_i`, `f_{i−1} += X_iᵀ f_i`. O(n) per call, no allocation.

use crate::robot::data::{RobotData, Scratch};
use crate::robot::dual::{Dual, Real};
use crate::robot::error::{RobotError, check_vec};
use crate::robot::model::RobotModel;
use crate::robot::spatial::{Force, Motion, V3};

use super::kinematics::joint_transform;

/// One RNEA pass over `s.q`, `s.v`, `s.a`, writing `s.tau`.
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
        let h = body.inertia.apply(&v);
        let ia = body.inertia.apply(&a);
        let bias = v.cross_force(&h);
        s.force[i] = Force {
            ang: ia.ang + bias.ang,
            lin: ia.lin + bias.lin,
        };
        s.rot[i] = rot;
        s.trans[i] = trans;
        s.vel[i] = v;
        s.acc[i] = a;
    }
    // backward pass: tip → base
    for i in (0..n).rev() {
        let body = &model.bodies[i];
        let f = s.force[i];
        s.tau[i] = if body.prismatic {
            f.lin.dot_f(body.axis)
        } else {
            f.ang.dot_f(body.axis)
        };
        if i > 0 {
            let fp = f.to_parent(&s.rot[i], s.trans[i]);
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
/// use evomotion::robot::{RobotModel, rnea, gravity_torques};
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
