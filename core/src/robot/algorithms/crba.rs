//! Joint-space mass matrix by the composite-rigid-body algorithm (Featherstone, *RBDA* §6.2).
//!
//! Backward pass accumulates composite inertias `Iᶜ_{i−1} += X_iᵀ Iᶜ_i X_i`; then column `i` is
//! `F = Iᶜ_i S_i`, `M_ii = S_iᵀF`, and `M_ji = S_jᵀ (X…ᵀ F)` for the ancestors `j < i`. O(n²).

use crate::robot::data::RobotData;
use crate::robot::error::{RobotError, check_vec};
use crate::robot::model::RobotModel;
use crate::robot::spatial::{Motion, V3};
use nalgebra::DMatrix;

use super::kinematics::joint_transform;

/// The symmetric positive-definite joint-space inertia matrix `M(q)` (kg·m², kg for prismatic rows).
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad `q`.
pub fn mass_matrix<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    q: &[f64],
) -> Result<&'d DMatrix<f64>, RobotError> {
    let n = model.nv();
    check_vec("q", q, n)?;
    let s = &mut data.real;
    for (i, body) in model.bodies.iter().enumerate() {
        let (rot, trans) = joint_transform(body, q[i]);
        s.rot[i] = rot;
        s.trans[i] = trans;
        data.composite[i] = body.inertia;
    }
    // backward pass: composite inertias
    for i in (1..n).rev() {
        let child = data.composite[i].to_parent(&s.rot[i], s.trans[i]);
        data.composite[i - 1] = data.composite[i - 1].plus(&child);
    }
    let subspace = |i: usize| {
        let body = &model.bodies[i];
        if body.prismatic {
            Motion {
                ang: V3::zero(),
                lin: body.axis,
            }
        } else {
            Motion {
                ang: body.axis,
                lin: V3::zero(),
            }
        }
    };
    for i in 0..n {
        let si = subspace(i);
        let mut f = data.composite[i].apply(&si);
        data.mass[(i, i)] = si.dot(&f);
        let mut j = i;
        while j > 0 {
            f = f.to_parent(&s.rot[j], s.trans[j]);
            j -= 1;
            let m = subspace(j).dot(&f);
            data.mass[(i, j)] = m;
            data.mass[(j, i)] = m;
        }
    }
    Ok(&data.mass)
}
