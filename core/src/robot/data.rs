//! [`RobotData`]: every intermediate and result of one evaluation, sized once for a model and reused
//! so that the algorithms allocate nothing.

use super::dual::{Dual, Lanes4, Real};
use super::model::{Pose, RobotModel};
use super::spatial::{Force, Inertia, M3, Motion, V3};
use nalgebra::{DMatrix, Matrix6xX};

/// Per-pass scratch of the recursive algorithms for one scalar type.
#[derive(Clone, Debug)]
pub(crate) struct Scratch<T> {
    pub q: Vec<T>,
    pub v: Vec<T>,
    pub a: Vec<T>,
    /// Rotation parent ← body i.
    pub rot: Vec<M3<T>>,
    /// Body i origin in parent coordinates.
    pub trans: Vec<V3<T>>,
    /// `(sin, cos)` of body i's joint rotation when it is an axis turn (`AxisTurn`), else unused.
    pub turn: Vec<(T, T)>,
    pub vel: Vec<Motion<T>>,
    pub acc: Vec<Motion<T>>,
    pub force: Vec<Force<T>>,
    pub tau: Vec<T>,
}

impl<T: Real> Scratch<T> {
    fn new(n: usize) -> Self {
        Scratch {
            q: vec![T::default(); n],
            v: vec![T::default(); n],
            a: vec![T::default(); n],
            rot: vec![M3::identity(); n],
            trans: vec![V3::zero(); n],
            turn: vec![(T::default(), T::default()); n],
            vel: vec![Motion::default(); n],
            acc: vec![Motion::default(); n],
            force: vec![Force::default(); n],
            tau: vec![T::default(); n],
        }
    }
}

/// Scratch of the closed-form partials (`algorithms::partials`), one entry per body, base
/// coordinates.
#[derive(Clone, Debug)]
pub(crate) struct Partials {
    pub axis: Vec<Motion<f64>>,
    pub vel: Vec<Motion<f64>>,
    pub inertia: Vec<Inertia>,
    pub composite: Vec<Inertia>,
    /// `f_i`, then the subtree sum `F_i`.
    pub force: Vec<Force<f64>>,
    /// `I_i v_i`, then the subtree sum `H_i`.
    pub momentum: Vec<Force<f64>>,
    pub u: Vec<Motion<f64>>,
    pub c: Vec<Motion<f64>>,
    pub alpha: Vec<Force<f64>>,
    pub beta: Vec<Force<f64>>,
    pub d: Vec<Force<f64>>,
    pub e: Vec<Force<f64>>,
}

impl Partials {
    fn new(n: usize) -> Self {
        let m = vec![Motion::default(); n];
        let f = vec![Force::default(); n];
        let i = vec![Inertia::default(); n];
        Partials {
            axis: m.clone(),
            vel: m.clone(),
            inertia: i.clone(),
            composite: i,
            force: f.clone(),
            momentum: f.clone(),
            u: m.clone(),
            c: m,
            alpha: f.clone(),
            beta: f.clone(),
            d: f.clone(),
            e: f,
        }
    }
}

/// Scratch and results for one model (see [`RobotModel::make_data`]). Not shared between threads:
/// give each worker its own.
#[derive(Clone, Debug)]
pub struct RobotData {
    pub(crate) real: Scratch<f64>,
    pub(crate) dual: Scratch<Dual>,
    /// Four samples per pass, for `rnea_many`.
    pub(crate) lanes: Scratch<Lanes4>,
    /// For `rnea_partials`.
    pub(crate) partials: Partials,
    pub(crate) tau: Vec<f64>,
    pub(crate) dtau: Vec<f64>,
    /// World (base-frame) pose of each body after `forward_kinematics`.
    pub(crate) world: Vec<Pose>,
    pub(crate) jacobian: Matrix6xX<f64>,
    pub(crate) mass: DMatrix<f64>,
    pub(crate) composite: Vec<Inertia>,
    pub(crate) ik: crate::robot::algorithms::IkScratch,
}

impl RobotData {
    /// Scratch sized for `model`.
    pub fn new(model: &RobotModel) -> RobotData {
        let n = model.nv();
        RobotData {
            real: Scratch::new(n),
            dual: Scratch::new(n),
            lanes: Scratch::new(n),
            partials: Partials::new(n),
            tau: vec![0.0; n],
            dtau: vec![0.0; n],
            world: vec![Pose::identity(); n],
            jacobian: Matrix6xX::zeros(n),
            mass: DMatrix::zeros(n, n),
            composite: vec![Inertia::default(); n],
            ik: crate::robot::algorithms::IkScratch::new(n),
        }
    }
    /// The torques of the last `rnea`/`rnea_derivative`/`gravity_torques` call.
    pub fn tau(&self) -> &[f64] {
        &self.tau
    }
    /// Base-frame position of body `i`'s frame origin after `forward_kinematics`.
    ///
    /// # Panics
    /// If `i >= nv`.
    pub fn body_position(&self, i: usize) -> nalgebra::Vector3<f64> {
        self.world[i].trans.to_na()
    }
    /// Base-frame orientation of body `i` after `forward_kinematics`.
    ///
    /// # Panics
    /// If `i >= nv`.
    pub fn body_rotation(&self, i: usize) -> nalgebra::Matrix3<f64> {
        self.world[i].rot.to_na()
    }
}
