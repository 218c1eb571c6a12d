//! Motion primitives and their torque cost.
//!
//! A primitive is one reaching motion for one condition (the reach target, m, base frame): a
//! [`Trajectory`] of `GRID_SAMPLES` × nv joint samples on normalised time with its duration, where it
//! came from ([`Origin`]), and its torque cost `J = ½∫₀ᵀ ‖τ‖² dt` (N²·m²·s), see [`torque_cost`].

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::motion::{self, GRID_SAMPLES, Trajectory, grid_times};
use crate::robot::{RobotData, RobotError, RobotModel, rnea_many};

/// Where a primitive came from.
///
/// Serialised as `{"kind":"human","source":…}` or `{"kind":"evolved","generation":g}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Origin {
    /// Retargeted from a human demonstration (generation 0).
    Human {
        /// The demonstration it came from, e.g. the trial file name.
        source: String,
    },
    /// An offspring that survived selection at this generation (≥ 1).
    Evolved {
        /// Generation that produced it.
        generation: u32,
    },
}

/// One motion primitive: a condition and the joint trajectory that reaches it.
#[derive(Debug, Clone)]
pub struct Primitive {
    /// Identifier, unique within a database (kept across generations).
    pub id: String,
    /// The condition: reach target, m, base frame.
    pub condition: [f64; 3],
    /// Joint samples (`GRID_SAMPLES` × nv, column j = joint j) and duration (s).
    pub trajectory: Trajectory,
    /// Human demonstration or evolved offspring.
    pub origin: Origin,
    /// Torque cost `½∫‖τ‖² dt`, N²·m²·s, as computed by [`torque_cost`].
    pub cost: f64,
    /// The generation-0 (human) samples, kept once the primitive has evolved, to measure drift.
    pub human: Option<DMatrix<f64>>,
}

impl Primitive {
    /// Number of joints (columns of the samples).
    pub fn nv(&self) -> usize {
        self.trajectory.samples.ncols()
    }

    /// Checks what a database relies on: finite condition, positive finite duration,
    /// `GRID_SAMPLES` × `nv` finite samples, finite non-negative cost, human samples of the same shape.
    ///
    /// Returns the offending sub-field (`"condition"`, `"duration"`, `"samples[17][2]"`, `"cost"`,
    /// `"human"`…) and the problem.
    pub(crate) fn check(&self, nv: usize) -> Result<(), (String, String)> {
        if self.id.is_empty() {
            return Err(("id".into(), "must not be empty".into()));
        }
        if let Some(a) = self.condition.iter().position(|v| !v.is_finite()) {
            return Err((format!("condition[{a}]"), "must be finite".into()));
        }
        let duration = self.trajectory.duration;
        if !(duration.is_finite() && duration > 0.0) {
            return Err((
                "duration".into(),
                format!("must be finite and positive, got {duration}"),
            ));
        }
        check_samples("samples", &self.trajectory.samples, nv)?;
        if !(self.cost.is_finite() && self.cost >= 0.0) {
            return Err((
                "cost".into(),
                format!("must be finite and non-negative, got {}", self.cost),
            ));
        }
        if let Some(human) = &self.human {
            check_samples("human", human, nv)?;
        }
        Ok(())
    }
}

fn check_samples(name: &str, samples: &DMatrix<f64>, nv: usize) -> Result<(), (String, String)> {
    if samples.nrows() != GRID_SAMPLES || samples.ncols() != nv {
        return Err((
            name.to_string(),
            format!(
                "shape {}×{}, expected {GRID_SAMPLES}×{nv}",
                samples.nrows(),
                samples.ncols()
            ),
        ));
    }
    for k in 0..GRID_SAMPLES {
        for j in 0..nv {
            let v = samples[(k, j)];
            if !v.is_finite() {
                return Err((
                    format!("{name}[{k}][{j}]"),
                    format!("must be finite, got {v}"),
                ));
            }
        }
    }
    Ok(())
}

/// Torque cost `J = ½∫₀ᵀ ‖τ(q, q̇, q̈)‖² dt` of a trajectory, N²·m²·s.
///
/// τ is inverse dynamics (RNEA, gravity along −z of the base) at the `GRID_SAMPLES` knots, with q̇
/// and q̈ from the trajectory's interpolant (`knot_states`); the integral is the trapezoid rule on
/// the uniform grid `t_k = k·T/(GRID_SAMPLES − 1)`. This is THE cost used everywhere: the evolution
/// objective, survivor selection, reports and responses must all equal it.
///
/// # Errors
/// [`RobotError`] if the trajectory's joint count does not match the model.
pub fn torque_cost(
    model: &RobotModel,
    data: &mut RobotData,
    trajectory: &Trajectory,
) -> Result<f64, RobotError> {
    let (q, qd, qdd) = trajectory.knot_states();
    let nv = q.ncols();
    if nv != model.nv() {
        return Err(RobotError::Dimension {
            name: "trajectory joints",
            expected: model.nv(),
            got: nv,
        });
    }
    // sample-major copies (the transposes' column-major storage), as rnea_many takes them
    let (q, qd, qdd) = (q.transpose(), qd.transpose(), qdd.transpose());
    let mut efforts = vec![0.0; GRID_SAMPLES * nv];
    rnea_many(
        model,
        data,
        q.as_slice(),
        qd.as_slice(),
        qdd.as_slice(),
        &mut efforts,
    )?;
    Ok(motion::torque_cost(
        &grid_times(trajectory.duration),
        &efforts,
        nv,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{GRAVITY, gravity_torques};

    /// A point mass `m` at distance `l` from a revolute joint about +y (a pendulum, horizontal at 0).
    fn pendulum(m: f64, l: f64) -> RobotModel {
        let urdf = format!(
            r#"<robot name="pendulum">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="{l} 0 0"/><mass value="{m}"/>
      <inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial>
  </link>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="100" velocity="10"/></joint>
</robot>"#
        );
        RobotModel::from_urdf_str(&urdf, "base", "arm").unwrap()
    }

    #[test]
    fn torque_cost_of_a_steady_swing_matches_the_closed_form() {
        // q(t) = q0 + ω t: q̈ = 0, so τ = ∂V/∂q = −m g l cos q and
        // J = ½ m²g²l² ∫₀ᵀ cos²(q0 + ωt) dt = ½ m²g²l² [T/2 + (sin 2(q0+ωT) − sin 2q0)/(4ω)]
        let (m, l, q0, qf, duration) = (2.0, 0.4, -0.6, 0.9, 1.5);
        let model = pendulum(m, l);
        let mut data = model.make_data();
        let samples = DMatrix::from_fn(GRID_SAMPLES, 1, |k, _| {
            q0 + (qf - q0) * k as f64 / (GRID_SAMPLES - 1) as f64
        });
        let trajectory = Trajectory::new(duration, samples).unwrap();
        let cost = torque_cost(&model, &mut data, &trajectory).unwrap();
        let g = GRAVITY;
        let omega = (qf - q0) / duration;
        let integral = duration / 2.0 + ((2.0 * qf).sin() - (2.0 * q0).sin()) / (4.0 * omega);
        let exact = 0.5 * (m * g * l).powi(2) * integral;
        // trapezoid rule on 100 intervals: relative error O(h²) ≈ 1e-5 here
        assert!(
            ((cost - exact) / exact).abs() < 1e-4,
            "cost {cost}, closed form {exact}"
        );
        assert!(
            ((cost - exact) / exact).abs() > 1e-12,
            "quadrature is the trapezoid rule, not exact"
        );
    }

    #[test]
    fn torque_cost_of_holding_still_is_half_duration_times_squared_gravity_torque() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let q: Vec<f64> = (0..model.nv())
            .map(|j| 0.5 * (model.lower_limits()[j] + model.upper_limits()[j]))
            .collect();
        let samples = DMatrix::from_fn(GRID_SAMPLES, model.nv(), |_, j| q[j]);
        let duration = 2.0;
        let cost = torque_cost(
            &model,
            &mut data,
            &Trajectory::new(duration, samples).unwrap(),
        )
        .unwrap();
        let g2: f64 = gravity_torques(&model, &mut data, &q)
            .unwrap()
            .iter()
            .map(|t| t * t)
            .sum();
        assert!(g2 > 1.0, "the arm feels gravity at mid-range");
        assert!(
            (cost - 0.5 * duration * g2).abs() < 1e-9 * cost,
            "{cost} vs {}",
            0.5 * duration * g2
        );
    }

    #[test]
    fn torque_cost_refuses_a_trajectory_for_another_robot() {
        let model = pendulum(1.0, 1.0);
        let mut data = model.make_data();
        let trajectory = Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 2)).unwrap();
        assert!(torque_cost(&model, &mut data, &trajectory).is_err());
    }
}
