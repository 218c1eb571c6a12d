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
/// Serialised as `{"kind":"human","source":…}` or `{"kind":"evolved","generation":g}`, with
/// `"hand_from_ancestor":true` for an offspring that keeps its ancestor's hand path
/// ([`Origin::Evolved::hand_from_ancestor`]; absent when false).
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
        /// The evolution changed only the arm's redundancy: the fingertip path is its human
        /// ancestor's (within the evolution's band), so an answer synthesised from such
        /// primitives takes its hand path from their ancestors (`generate::hand`).
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        hand_from_ancestor: bool,
    },
}

impl Origin {
    /// An offspring of `generation` whose hand path is its own (the default operator's).
    #[must_use]
    pub fn evolved(generation: u32) -> Self {
        Origin::Evolved {
            generation,
            hand_from_ancestor: false,
        }
    }
}

/// One motion primitive: a condition and the joint trajectory that reaches it.
///
/// Valid by construction ([`Primitive::new`], [`Primitive::with_human`]): a non-empty id, a finite
/// condition, a finite non-negative cost and human samples of the trajectory's shape.
#[derive(Debug, Clone)]
pub struct Primitive {
    /// Identifier, unique within a database (kept across generations).
    id: String,
    /// The condition: reach target, m, base frame.
    condition: [f64; 3],
    /// Joint samples (`GRID_SAMPLES` × nv, column j = joint j) and duration (s).
    trajectory: Trajectory,
    /// Human demonstration or evolved offspring.
    origin: Origin,
    /// Torque cost `½∫‖τ‖² dt`, N²·m²·s, as computed by [`torque_cost`].
    cost: f64,
    /// The generation-0 (human) motion (the trajectory's duration), kept once the primitive has
    /// evolved: to measure drift, and the hand path of [`Origin::Evolved::hand_from_ancestor`].
    human: Option<Trajectory>,
    /// The motion whose fingertip path this offspring keeps, when it is not its human ancestor's:
    /// an offspring of [`Origin::Evolved::hand_from_ancestor`] whose parent had evolved its hand
    /// path (by another operator) keeps that parent's hand ([`Primitive::hand_source`]).
    hand: Option<Trajectory>,
}

/// Why a primitive was refused: the offending field and the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("primitive {id:?} {field}: {problem}")]
pub struct PrimitiveError {
    /// The primitive's id as given.
    pub id: String,
    /// The offending field: `id`, `condition[1]`, `cost`, `human`, `human[17][2]`.
    pub field: String,
    /// What is wrong with it.
    pub problem: String,
}

impl PrimitiveError {
    /// The same refusal as a database error for the primitive at `index` of a list.
    pub fn at(self, index: usize) -> super::DatabaseError {
        super::DatabaseError::Primitive {
            index,
            id: self.id,
            field: self.field,
            problem: self.problem,
        }
    }
}

impl Primitive {
    /// A primitive without human samples (see [`Primitive::with_human`]).
    ///
    /// # Errors
    /// [`PrimitiveError`] for an empty id, a non-finite condition or a cost that is not finite
    /// and non-negative (the trajectory is valid by its own construction).
    pub fn new(
        id: impl Into<String>,
        condition: [f64; 3],
        trajectory: Trajectory,
        origin: Origin,
        cost: f64,
    ) -> Result<Self, PrimitiveError> {
        let id = id.into();
        let refuse = |field: String, problem: String| PrimitiveError {
            id: id.clone(),
            field,
            problem,
        };
        if id.is_empty() {
            return Err(refuse("id".into(), "must not be empty".into()));
        }
        if let Some(a) = condition.iter().position(|v| !v.is_finite()) {
            return Err(refuse(format!("condition[{a}]"), "must be finite".into()));
        }
        if !(cost.is_finite() && cost >= 0.0) {
            return Err(refuse(
                "cost".into(),
                format!("must be finite and non-negative, got {cost}"),
            ));
        }
        Ok(Primitive {
            id,
            condition,
            trajectory,
            origin,
            cost,
            human: None,
            hand: None,
        })
    }

    /// The same primitive keeping `human`, its generation-0 samples (to measure drift).
    ///
    /// # Errors
    /// [`PrimitiveError`] (field `human`) unless `human` has the trajectory's shape and is finite.
    pub fn with_human(self, human: DMatrix<f64>) -> Result<Self, PrimitiveError> {
        let human = self.kept_motion("human", human)?;
        Ok(Primitive {
            human: Some(human),
            ..self
        })
    }

    /// The same primitive keeping `hand`, the motion whose fingertip path it keeps
    /// ([`Primitive::hand_source`]).
    ///
    /// # Errors
    /// [`PrimitiveError`] (field `hand`) unless `hand` has the trajectory's shape and is finite.
    pub fn with_hand(self, hand: DMatrix<f64>) -> Result<Self, PrimitiveError> {
        let hand = self.kept_motion("hand", hand)?;
        Ok(Primitive {
            hand: Some(hand),
            ..self
        })
    }

    /// `samples` as a motion of this primitive's duration, refused (naming `field`) unless they
    /// have its trajectory's shape and are finite.
    fn kept_motion(
        &self,
        field: &str,
        samples: DMatrix<f64>,
    ) -> Result<Trajectory, PrimitiveError> {
        let refuse = |field: String, problem: String| PrimitiveError {
            id: self.id.clone(),
            field,
            problem,
        };
        check_samples(field, &samples, self.nv()).map_err(|(f, problem)| refuse(f, problem))?;
        Trajectory::new(self.trajectory.duration(), samples)
            .map_err(|e| refuse(field.into(), e.to_string()))
    }

    /// The kept hand motion's samples ([`Primitive::with_hand`]), when there is one.
    pub fn hand(&self) -> Option<&DMatrix<f64>> {
        self.hand.as_ref().map(Trajectory::samples)
    }

    /// The motion whose fingertip path the redundancy operator keeps and an answer follows: the
    /// kept hand motion ([`Primitive::with_hand`]); else the human ancestor's for an offspring of
    /// [`Origin::Evolved::hand_from_ancestor`]; else the primitive's own motion (a human
    /// demonstration, or an offspring that evolved its hand path).
    pub fn hand_source(&self) -> &Trajectory {
        if let Some(hand) = &self.hand {
            return hand;
        }
        match (&self.origin, &self.human) {
            (
                Origin::Evolved {
                    hand_from_ancestor: true,
                    ..
                },
                Some(human),
            ) => human,
            _ => &self.trajectory,
        }
    }

    /// The same primitive with another torque cost (N²·m²·s), e.g. recomputed by [`torque_cost`].
    ///
    /// # Errors
    /// [`PrimitiveError`] (field `cost`) unless `cost` is finite and non-negative.
    pub fn with_cost(self, cost: f64) -> Result<Self, PrimitiveError> {
        if !(cost.is_finite() && cost >= 0.0) {
            return Err(PrimitiveError {
                id: self.id,
                field: "cost".into(),
                problem: format!("must be finite and non-negative, got {cost}"),
            });
        }
        Ok(Primitive { cost, ..self })
    }

    /// Identifier, unique within a database (kept across generations).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The condition: reach target, m, base frame.
    pub fn condition(&self) -> [f64; 3] {
        self.condition
    }

    /// Joint samples and duration.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// Human demonstration or evolved offspring.
    pub fn origin(&self) -> &Origin {
        &self.origin
    }

    /// Torque cost `½∫‖τ‖² dt`, N²·m²·s, as computed by [`torque_cost`].
    pub fn cost(&self) -> f64 {
        self.cost
    }

    /// The generation-0 (human) samples, kept once the primitive has evolved.
    pub fn human(&self) -> Option<&DMatrix<f64>> {
        self.human.as_ref().map(Trajectory::samples)
    }

    /// Samples of the real reach: the generation-0 (human) samples when kept, else its own.
    pub fn real_samples(&self) -> &DMatrix<f64> {
        self.real_motion().samples()
    }

    /// The real reach: the generation-0 (human) motion when kept, else its own.
    pub fn real_motion(&self) -> &Trajectory {
        self.human.as_ref().unwrap_or(&self.trajectory)
    }

    /// Whether this primitive's motion is not its hand path's own: an offspring evolved with
    /// [`Origin::Evolved::hand_from_ancestor`] that kept its ancestor.
    pub fn follows_ancestor_hand(&self) -> bool {
        matches!(
            self.origin,
            Origin::Evolved {
                hand_from_ancestor: true,
                ..
            }
        ) && self.human.is_some()
    }

    /// The subject (person) of the reach: the text before the first `_` of the file name of its
    /// human source; for an evolved primitive that kept its real reach, the text before the first
    /// `_` of its id (an evolved primitive keeps its human ancestor's id, `ADL001_forward_R_3`).
    /// `None` for a primitive with neither. Leave-one-subject-out folds and the evolution's
    /// answers rule group reaches by it.
    pub fn subject(&self) -> Option<String> {
        let before_underscore = |name: &str| -> Option<String> {
            let (subject, _) = name.split_once('_')?;
            (!subject.is_empty()).then(|| subject.to_owned())
        };
        match &self.origin {
            Origin::Human { source } if !source.is_empty() => {
                let name = std::path::Path::new(source)
                    .file_name()
                    .and_then(|n| n.to_str())
                    .unwrap_or(source);
                Some(name.split('_').next().unwrap_or(name).to_owned())
            }
            Origin::Evolved { .. } if self.human.is_some() => before_underscore(&self.id),
            _ => None,
        }
    }

    /// Number of joints (columns of the samples).
    pub fn nv(&self) -> usize {
        self.trajectory.nv()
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
    Ok(motion::torque_integral(
        &grid_times(trajectory.duration()),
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

    fn human(id: &str) -> Origin {
        Origin::Human { source: id.into() }
    }

    #[test]
    fn a_primitive_refuses_what_a_database_cannot_use_naming_the_field() {
        let trajectory = Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 2)).unwrap();
        let refused = |r: Result<Primitive, PrimitiveError>| r.unwrap_err().field;
        let new = |id: &str, condition, cost| {
            Primitive::new(id, condition, trajectory.clone(), human(id), cost)
        };
        assert_eq!(refused(new("", [0.0; 3], 1.0)), "id");
        assert_eq!(refused(new("a", [0.0, 0.0, f64::NAN], 1.0)), "condition[2]");
        assert_eq!(refused(new("a", [0.0; 3], -1.0)), "cost");
        assert_eq!(refused(new("a", [0.0; 3], f64::INFINITY)), "cost");
        let ok = new("a", [0.1, 0.2, 0.3], 2.5).unwrap();
        assert_eq!(
            (ok.id(), ok.condition(), ok.cost()),
            ("a", [0.1, 0.2, 0.3], 2.5)
        );
        assert!(ok.human().is_none());
        let err = ok.clone().with_human(DMatrix::zeros(5, 2)).unwrap_err();
        assert_eq!(err.field, "human");
        assert!(err.to_string().contains("5×2"), "{err}");
        let mut bad = DMatrix::zeros(GRID_SAMPLES, 2);
        bad[(17, 1)] = f64::NAN;
        assert_eq!(refused(ok.clone().with_human(bad)), "human[17][1]");
        assert_eq!(refused(ok.clone().with_cost(f64::NAN)), "cost");
        let kept = ok.with_human(DMatrix::zeros(GRID_SAMPLES, 2)).unwrap();
        assert_eq!(kept.human().map(|h| h.shape()), Some((GRID_SAMPLES, 2)));
        assert_eq!(kept.with_cost(0.0).unwrap().cost(), 0.0);
    }

    #[test]
    fn a_trajectory_cannot_be_given_a_bad_duration() {
        let trajectory = Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 1)).unwrap();
        for bad in [-1.0, 0.0, f64::NAN, f64::INFINITY] {
            assert!(trajectory.clone().with_duration(bad).is_err(), "{bad}");
        }
        assert_eq!(trajectory.with_duration(2.0).unwrap().duration(), 2.0);
    }

    #[test]
    fn torque_cost_refuses_a_trajectory_for_another_robot() {
        let model = pendulum(1.0, 1.0);
        let mut data = model.make_data();
        let trajectory = Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 2)).unwrap();
        assert!(torque_cost(&model, &mut data, &trajectory).is_err());
    }
}
