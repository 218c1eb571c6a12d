//! The partial derivatives `∂τ/∂q` and `∂τ/∂q̇` of inverse dynamics in closed form, one O(n²) pass
//! in base-frame (world) coordinates instead of `2·nv` directional derivatives.
//!
//! Every quantity below is a spatial vector in base coordinates about the base origin. `S_i` is
//! joint i's motion axis, `v_i`, `a_i` body i's velocity and acceleration (the base accelerating by
//! `−g`), `I_i` its inertia, `f_i = I_i a_i + v_i ×* I_i v_i`, and for a chain `F_i = Σ_{k≥i} f_k`,
//! `τ_i = S_iᵀ F_i`. Moving `q_j` turns everything beyond joint j about `S_j` (`∂X/∂q_j = S_j × X`
//! for an axis, `S_j ×* f − I (S_j ×)` for an inertia: a 1-DOF joint's motion is a screw, revolute
//! or prismatic alike), but `v_k` and `a_k` also carry the parts of joints before j, which do not
//! turn. Writing `u_j = v_{j−1} × S_j` and `c_j = −S_j × a_{j−1} − u_j × v_{j−1}` (with
//! `v_{−1} = 0`, `a_{−1} = −g`), for `k ≥ j`:
//!
//! - `∂v_k/∂q_j = S_j × v_k + u_j`, `∂a_k/∂q_j = S_j × a_k + c_j + u_j × v_k`;
//! - `∂v_k/∂q̇_j = S_j`, `∂a_k/∂q̇_j = 2u_j + S_j × v_k`.
//!
//! The parts that turn with the body give `S_j ×* f_k`, which for `j ≤ i` cancels against the turn
//! of `S_i` in `τ_i`. With the subtree sums `Ic_i = Σ I_k`, `H_i = Σ I_k v_k` and the symmetric
//! `R_i = Σ (v_k ×* I_k − I_k v_k ×)`, and `α_i = Ic_i S_i`, `β_i = R_i S_i − S_i ×* H_i`:
//!
//! - `j ≤ i`: `∂τ_i/∂q_j = α_i·c_j + β_i·u_j`, `∂τ_i/∂q̇_j = 2α_i·u_j + β_i·S_j`;
//! - `j > i`: `∂τ_i/∂q_j = S_i·D_j`, `∂τ_i/∂q̇_j = S_i·E_j` with
//!   `D_j = S_j ×* F_j + Ic_j c_j + R_j u_j + u_j ×* H_j` and `E_j = 2 Ic_j u_j + R_j S_j + S_j ×* H_j`.
//!
//! This is the structure of Carpentier and Mansard's analytical RNEA derivatives (RSS 2018),
//! written out here for a serial chain. The tests hold it to the dual-number directional
//! derivatives ([`super::rnea_derivative`]), an independent implementation, on three chains.

use nalgebra::DMatrix;

use crate::robot::data::RobotData;
use crate::robot::model::RobotModel;
use crate::robot::spatial::{Force, Inertia, M3, Motion, V3};

use super::kinematics::joint_transform;

/// `(v ×* I − I v ×) x`: one body's term of `R` applied to `x`.
#[inline(always)]
fn variation(inertia: &Inertia, v: &Motion<f64>, x: &Motion<f64>) -> Force<f64> {
    v.cross_force(&inertia.apply(x)) - inertia.apply(&v.cross_motion(x))
}

/// τ into `data.tau`, `∂τ/∂q` and `∂τ/∂q̇` into `dq` and `dv` (`n × n`, entry `(i, j)` is
/// `∂τ_i/∂q_j`). Inputs are checked by the caller.
pub(crate) fn partials(
    model: &RobotModel,
    data: &mut RobotData,
    q: &[f64],
    v: &[f64],
    a: &[f64],
    dq: &mut DMatrix<f64>,
    dv: &mut DMatrix<f64>,
) {
    let n = model.nv();
    let (s, tau) = (&mut data.partials, &mut data.tau);
    let base_acc = Motion {
        ang: V3::zero(),
        lin: -model.gravity,
    };
    // forward: poses, axes, velocities, accelerations, inertias, body forces
    let (mut rot, mut trans) = (M3::identity(), V3::zero());
    let (mut v_prev, mut a_prev) = (Motion::default(), base_acc);
    for (i, body) in model.bodies.iter().enumerate() {
        let (r, t) = joint_transform(body, q[i]);
        trans += rot.mul_vec(t);
        rot = rot.mul_mat(&r);
        let axis = rot.mul_vec(body.axis);
        let axis_motion = if body.prismatic {
            Motion {
                ang: V3::zero(),
                lin: axis,
            }
        } else {
            Motion {
                ang: axis,
                lin: trans.cross(axis),
            }
        };
        let vi = v_prev + axis_motion * v[i];
        let ai = a_prev + axis_motion * a[i] + vi.cross_motion(&axis_motion) * v[i];
        let inertia = body.inertia.to_parent(&rot, trans);
        let h = inertia.apply(&vi);
        s.force[i] = inertia.apply(&ai) + vi.cross_force(&h);
        s.momentum[i] = h;
        let u = v_prev.cross_motion(&axis_motion);
        let c = -axis_motion.cross_motion(&a_prev) - u.cross_motion(&v_prev);
        s.axis[i] = axis_motion;
        s.vel[i] = vi;
        s.inertia[i] = inertia;
        s.u[i] = u;
        s.c[i] = c;
        v_prev = vi;
        a_prev = ai;
    }
    // backward: subtree sums, and R_i applied to S_i and u_i
    for i in (0..n).rev() {
        if i + 1 < n {
            s.force[i] = s.force[i] + s.force[i + 1];
            s.momentum[i] = s.momentum[i] + s.momentum[i + 1];
            s.composite[i] = s.inertia[i].plus(&s.composite[i + 1]);
        } else {
            s.composite[i] = s.inertia[i];
        }
        let (mut rs, mut ru) = (Force::default(), Force::default());
        for k in i..n {
            rs = rs + variation(&s.inertia[k], &s.vel[k], &s.axis[i]);
            ru = ru + variation(&s.inertia[k], &s.vel[k], &s.u[i]);
        }
        let (axis, u, c) = (s.axis[i], s.u[i], s.c[i]);
        let ic = &s.composite[i];
        let (f, h) = (s.force[i], s.momentum[i]);
        tau[i] = axis.dot(&f);
        s.alpha[i] = ic.apply(&axis);
        s.beta[i] = rs - axis.cross_force(&h);
        s.d[i] = (axis.cross_force(&f) + ic.apply(&c)) + (ru + u.cross_force(&h));
        s.e[i] = ic.apply(&(u * 2.0)) + rs + axis.cross_force(&h);
    }
    for i in 0..n {
        let (alpha, beta, axis) = (s.alpha[i], s.beta[i], s.axis[i]);
        for j in 0..n {
            let (dq_ij, dv_ij) = if j <= i {
                (
                    s.c[j].dot(&alpha) + s.u[j].dot(&beta),
                    2.0 * s.u[j].dot(&alpha) + s.axis[j].dot(&beta),
                )
            } else {
                (axis.dot(&s.d[j]), axis.dot(&s.e[j]))
            };
            dq[(i, j)] = dq_ij;
            dv[(i, j)] = dv_ij;
        }
    }
}
