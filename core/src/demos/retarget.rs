//! Retargeting a human reach to the robot: per-frame weighted inverse kinematics on the mapped elbow,
//! wrist and fingertip.
//!
//! Each frame's targets come from [`ArmMapping`] (shoulder-relative, scaled, rotated into the base
//! frame, placed at the robot's shoulder). Frame `k` is solved for
//!
//! ```text
//! q_k = argmin  Σ_p w_p² ‖x_p(q) − t_p,k‖²  +  μ² ‖q − q_{k−1}‖²      lo ≤ q ≤ hi,  held joints fixed
//!          q
//! ```
//!
//! with `p` ∈ {fingertip, wrist, elbow} and `x_p(q)` the robot's frame positions by forward
//! kinematics. The fingertip weight is the highest (it is what reaches the target); the elbow and wrist
//! keep the human's arm posture (the swivel of the arm about the shoulder–wrist line and the hand's
//! direction), which is what makes the joint paths human. Human and robot segment proportions differ,
//! so the three points cannot all be met: the weights decide who gives way (see [`TrackWeights`]).
//! The `μ` term pulls toward the previous frame so that directions the targets leave free (e.g. the
//! forearm roll when the wrist is straight) do not wander: the joint paths stay smooth. It biases a
//! well-determined direction by only `μ²/(w²ℓ²)` of one frame's motion (ℓ ≈ lever arm), i.e. nothing.
//!
//! The solver is Levenberg–Marquardt (Gauss–Newton steps on the normal equations with adaptive
//! damping, a step kept only if it lowers the cost), with joint limits handled by an active set inside
//! each step: a joint whose step would cross a limit is put on the limit and the step is re-solved
//! for the others. The waist (and any other held joint) has its column removed, i.e. stays at its held
//! value; the subjects kept their trunks still. Frames are solved in order, each warm-started from
//! the previous one; the first frame starts from an arm-hanging posture ([`start_posture`]) and is
//! solved to convergence. A frame beyond reach simply gets the minimiser, the closest posture.
//!
//! **Smoothing** (signals are smoothed before anything is differentiated). Before
//! anything is mapped, the elbow, wrist, fingertip and shoulder marker paths are low-passed
//! zero-phase at [`RetargetConfig::lowpass_hz`] (6 Hz, [`super::filter`]). Filtered markers are not
//! enough: where the targets leave a direction nearly free (the elbow swivel, the forearm roll near
//! the 2-DoF wrist near the posture where its axes line up) the frame-by-frame IK wanders between
//! nearly equal solutions, and the velocity limit makes it lag and catch up, both at the frame
//! scale. So the frame IK's postures are only the start of a whole-trial refinement
//! ([`RetargetConfig::trial_ik`], [`super::trial_ik`]): the same tracking over all frames at once
//! plus a penalty on `∫‖q̈‖²dt`, a smoothing spline in joint space that neither lags nor leads. The
//! check after it is [`super::import::ROUGHNESS_BOUND`].
//!
//! The frame IK (its solver and the reach test) is in `retarget/frame_ik.rs`. Cost: per iteration
//! one forward-kinematics pass and three frame Jacobians, then an `nv × nv` Cholesky solve; no
//! allocation after [`Retargeter::new`].

use nalgebra::{DMatrix, DVector, Vector3};

use super::DemosError;
use super::dataset::{Arm, TrialFrames, TrialInfo};
use super::filter::{DEFAULT_CUTOFF_HZ, ZeroPhaseLowpass};
use super::mapping::ArmMapping;
use super::trial_ik::{TrialIkConfig, TrialProblem};
pub use crate::robot::{ArmLinks, Placement, TrackWeights};
use crate::robot::{
    FrameId, RobotData, RobotModel, RobotProfile, forward_kinematics, frame_position,
};

mod frame_ik;

/// A target is *reachable* when a fingertip-only IK of the robot (waist held, within joint limits)
/// gets within this distance of it, m. See [`Retargeter::reachable`].
pub const REACH_TOLERANCE: f64 = 1e-3;

/// Settings of the retargeting IK.
#[derive(Debug, Clone, PartialEq)]
pub struct RetargetConfig {
    /// The robot links that play shoulder, elbow, wrist and fingertip.
    pub links: ArmLinks,
    /// Joints held at a fixed value, by name.
    pub held: Vec<(String, f64)>,
    /// The rest posture, one value per joint: where the first frame's IK starts (a joint on its
    /// limit moved 0.1 inside, [`start_posture`]) and where the robot's shoulder point and
    /// shoulder–wrist length are measured.
    pub rest: Vec<f64>,
    /// Where the people's shoulder sits and the scale factor.
    pub placement: Placement,
    /// Tracking weights.
    pub weights: TrackWeights,
    /// `μ`, the weight of the pull toward the previous frame's posture, m/rad (default 0.01; keep its
    /// ratio to the elbow and wrist weights, which set the stiffness of the directions it damps).
    pub smoothing: f64,
    /// Keep each frame-to-frame change within the joint's velocity limit times the frame interval
    /// (URDF `<limit velocity>`; default true). The human reaches are a little faster than the robot's
    /// velocity limits allow in places (mostly the forearm roll near the straight-wrist singularity,
    /// where a small change of hand direction needs a large roll); with this on, the robot lags there
    /// and catches up, instead of jumping.
    pub velocity_limited: bool,
    /// Iteration limit for frames after the first (default 60).
    pub max_iterations: usize,
    /// Iteration limit for the first frame, solved from the start posture (default 1000).
    pub first_frame_iterations: usize,
    /// Convergence: largest joint step, rad (default 1e-9).
    pub step_tolerance: f64,
    /// Cutoff of the zero-phase low-pass applied to the elbow, wrist, fingertip and shoulder marker
    /// paths before they are mapped and tracked, Hz (default 6, [`DEFAULT_CUTOFF_HZ`]; `None`: track
    /// the raw markers). See [`super::filter`].
    pub lowpass_hz: Option<f64>,
    /// The whole-trial refinement of the frame-by-frame solutions (default on; `None`: keep the
    /// frame IK's postures). See [`super::trial_ik`].
    pub trial_ik: Option<TrialIkConfig>,
}

impl RetargetConfig {
    /// The default settings for a robot profile: its arm links, held joints, rest posture,
    /// tracking weights and placement.
    pub fn for_profile(profile: &RobotProfile) -> Self {
        RetargetConfig {
            links: profile.arm.clone(),
            held: profile.hold.clone(),
            rest: profile.rest.clone(),
            placement: profile.placement,
            weights: profile.tracking,
            smoothing: 0.01,
            velocity_limited: true,
            max_iterations: 60,
            first_frame_iterations: 1000,
            step_tolerance: 1e-9,
            lowpass_hz: Some(DEFAULT_CUTOFF_HZ),
            trial_ik: Some(TrialIkConfig::default()),
        }
    }
}

/// Positions of the three tracked points along a trial, base frame, m.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackedPaths {
    /// Elbow per frame.
    pub elbow: Vec<Vector3<f64>>,
    /// Wrist per frame.
    pub wrist: Vec<Vector3<f64>>,
    /// Fingertip per frame.
    pub fingertip: Vec<Vector3<f64>>,
}

/// One retargeted trial at the capture rate.
#[derive(Debug, Clone)]
pub struct Retargeted {
    /// The trial's index row.
    pub trial: TrialInfo,
    /// The mapping used (scale, robot shoulder).
    pub mapping: ArmMapping,
    /// Frame times, s.
    pub times: Vec<f64>,
    /// Joint postures, one row per frame, `nv` columns (chain order), rad.
    pub postures: DMatrix<f64>,
    /// The mapped human points (the IK targets).
    pub human: TrackedPaths,
    /// The robot's points at the solved postures.
    pub robot: TrackedPaths,
    /// LM iterations used per frame.
    pub iterations: Vec<usize>,
}

impl Retargeted {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are no frames (never for a retargeted trial).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Per-frame distances robot − human of (elbow, wrist, fingertip), m.
    pub fn residuals(&self) -> Vec<[f64; 3]> {
        (0..self.len())
            .map(|k| {
                [
                    (self.robot.elbow[k] - self.human.elbow[k]).norm(),
                    (self.robot.wrist[k] - self.human.wrist[k]).norm(),
                    (self.robot.fingertip[k] - self.human.fingertip[k]).norm(),
                ]
            })
            .collect()
    }

    /// Largest change of any joint between consecutive frames, rad (per capture interval, 10 ms).
    pub fn max_joint_step(&self) -> f64 {
        let p = &self.postures;
        (1..p.nrows())
            .flat_map(|k| (0..p.ncols()).map(move |j| (p[(k, j)] - p[(k - 1, j)]).abs()))
            .fold(0.0, f64::max)
    }
}

/// The IK's start posture: the rest posture clamped into the limits, and a joint on a limit moved
/// 0.1 rad inside (so that, e.g., the default robot's straight elbow is not started on its stop).
/// Held joints take their held value.
pub fn start_posture(model: &RobotModel, rest: &[f64], held: &[(usize, f64)]) -> Vec<f64> {
    let lo = model.lower_limits();
    let hi = model.upper_limits();
    let mut q: Vec<f64> = (0..model.nv())
        .map(|j| {
            let x = rest.get(j).copied().unwrap_or(0.0).clamp(lo[j], hi[j]);
            if x <= lo[j] {
                (lo[j] + 0.1).min(0.5 * (lo[j] + hi[j]))
            } else if x >= hi[j] {
                (hi[j] - 0.1).max(0.5 * (lo[j] + hi[j]))
            } else {
                x
            }
        })
        .collect();
    for &(j, v) in held {
        q[j] = v;
    }
    q
}

/// Scratch and resolved frame ids for retargeting with one robot model; reuse it across trials.
pub struct Retargeter<'m> {
    model: &'m RobotModel,
    data: RobotData,
    config: RetargetConfig,
    /// Resolved tracked frames: elbow, wrist, fingertip.
    tracked: [FrameId; 3],
    shoulder_frame: FrameId,
    /// Held joints as (index, value).
    held: Vec<(usize, f64)>,
    /// Robot shoulder point (or the placement's) and shoulder–wrist length at the rest posture.
    shoulder_base: Vector3<f64>,
    shoulder_wrist: f64,
    // scratch
    normal: DMatrix<f64>,
    rhs: DVector<f64>,
    work: DMatrix<f64>,
    work_rhs: DVector<f64>,
    step: DVector<f64>,
    fixed: Vec<bool>,
    fixed_step: Vec<f64>,
    q: Vec<f64>,
    q_trial: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

/// The targets of one frame, base frame: elbow, wrist, fingertip.
pub type FrameTargets = [Vector3<f64>; 3];

impl<'m> Retargeter<'m> {
    /// Resolves the configured links and held joints on `model` and measures the robot's arm.
    ///
    /// # Errors
    /// [`DemosError::UnknownLink`] / [`DemosError::UnknownJoint`] for a name the model lacks,
    /// [`DemosError::BadLength`] for a degenerate arm, or a robot error from forward kinematics.
    pub fn new(model: &'m RobotModel, config: RetargetConfig) -> Result<Self, DemosError> {
        let frame = |link: &str| {
            model.frame(link).ok_or_else(|| DemosError::UnknownLink {
                link: link.to_string(),
            })
        };
        let shoulder_frame = frame(&config.links.shoulder)?;
        let tracked = [
            frame(&config.links.elbow)?,
            frame(&config.links.wrist)?,
            frame(&config.links.fingertip)?,
        ];
        let mut held = Vec::with_capacity(config.held.len());
        for (name, value) in &config.held {
            let j = model
                .joint_names()
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| DemosError::UnknownJoint {
                    joint: name.clone(),
                })?;
            held.push((j, *value));
        }
        let nv = model.nv();
        if config.rest.len() != nv {
            return Err(DemosError::BadLength {
                what: "rest posture (values per joint)",
                value: config.rest.len() as f64,
            });
        }
        let mut data = model.make_data();
        forward_kinematics(model, &mut data, &config.rest)?;
        let shoulder_link = frame_position(model, &data, shoulder_frame);
        let elbow = frame_position(model, &data, tracked[0]);
        let wrist = frame_position(model, &data, tracked[1]);
        let shoulder_wrist =
            config.placement.scale() * ((elbow - shoulder_link).norm() + (wrist - elbow).norm());
        let shoulder_base = config
            .placement
            .shoulder
            .map_or(shoulder_link, Vector3::from);
        if !(shoulder_wrist.is_finite() && shoulder_wrist > 0.0) {
            return Err(DemosError::BadLength {
                what: "robot shoulder-wrist",
                value: shoulder_wrist,
            });
        }
        Ok(Retargeter {
            model,
            data,
            config,
            tracked,
            shoulder_frame,
            held,
            shoulder_base,
            shoulder_wrist,
            normal: DMatrix::zeros(nv, nv),
            rhs: DVector::zeros(nv),
            work: DMatrix::zeros(nv, nv),
            work_rhs: DVector::zeros(nv),
            step: DVector::zeros(nv),
            fixed: vec![false; nv],
            fixed_step: vec![0.0; nv],
            q: vec![0.0; nv],
            q_trial: vec![0.0; nv],
            lo: vec![0.0; nv],
            hi: vec![0.0; nv],
        })
    }

    /// The model.
    pub fn model(&self) -> &RobotModel {
        self.model
    }

    /// The configuration in use.
    pub fn config(&self) -> &RetargetConfig {
        &self.config
    }

    /// Where the people's shoulder is placed, base frame, m: the robot's shoulder point at the rest
    /// posture unless the profile places it.
    pub fn shoulder_base(&self) -> Vector3<f64> {
        self.shoulder_base
    }

    /// The frame of the robot's shoulder link.
    pub fn shoulder_frame(&self) -> FrameId {
        self.shoulder_frame
    }

    /// The robot's shoulder–wrist length (shoulder–elbow + elbow–wrist at the rest posture) times the
    /// placement's scale, m: the length the people's arms are scaled to.
    pub fn shoulder_wrist(&self) -> f64 {
        self.shoulder_wrist
    }

    /// The held joints as (index, value).
    pub fn held(&self) -> &[(usize, f64)] {
        &self.held
    }

    /// The robot's (elbow, wrist, fingertip) positions at posture `q`, base frame.
    ///
    /// # Errors
    /// A robot error if `q` has the wrong length or is not finite.
    pub fn tracked_positions(&mut self, q: &[f64]) -> Result<FrameTargets, DemosError> {
        forward_kinematics(self.model, &mut self.data, q)?;
        Ok(self
            .tracked
            .map(|f| frame_position(self.model, &self.data, f)))
    }

    /// Retargets one trial: maps every frame and solves the IK frame by frame.
    ///
    /// `subject_shoulder_wrist` is the subject's modelled shoulder–wrist length, m (see
    /// [`Dataset::subject_shoulder_wrist`](super::Dataset::subject_shoulder_wrist)).
    ///
    /// # Errors
    /// [`DemosError::LeftArm`] for a left-arm trial (the robot's arm is a right arm),
    /// [`DemosError::BadLength`] for a bad length, or a robot error.
    pub fn retarget(
        &mut self,
        trial: &TrialInfo,
        frames: &TrialFrames,
        subject_shoulder_wrist: f64,
    ) -> Result<Retargeted, DemosError> {
        if trial.arm != Arm::Right {
            return Err(DemosError::LeftArm {
                trial: trial.name.clone(),
            });
        }
        let mapping = ArmMapping::new(
            self.shoulder_wrist,
            subject_shoulder_wrist,
            self.shoulder_base,
        )?
        .facing(self.config.placement.facing());
        let n = frames.len();
        let nv = self.model.nv();
        let rate_hz = (n - 1) as f64 / frames.times[n - 1];
        let marker_filter = self.filter(trial, self.config.lowpass_hz, rate_hz)?;
        let filtered = marker_filter.map(|f| TrialFrames {
            times: frames.times.clone(),
            fingertip: f.apply_points(&frames.fingertip),
            wrist: f.apply_points(&frames.wrist),
            elbow: f.apply_points(&frames.elbow),
            shoulder: f.apply_points(&frames.shoulder),
        });
        let frames = filtered.as_ref().unwrap_or(frames);
        let mut human = TrackedPaths::default();
        for k in 0..n {
            let s = &frames.shoulder[k];
            human.elbow.push(mapping.map(&frames.elbow[k], s));
            human.wrist.push(mapping.map(&frames.wrist[k], s));
            human.fingertip.push(mapping.map(&frames.fingertip[k], s));
        }
        let mut postures = DMatrix::zeros(n, nv);
        let mut robot = TrackedPaths::default();
        let mut iterations = Vec::with_capacity(n);
        let mut previous = start_posture(self.model, &self.config.rest, &self.held);
        for k in 0..n {
            let targets = [human.elbow[k], human.wrist[k], human.fingertip[k]];
            let (smoothing, limit, rate) = if k == 0 {
                // the start posture is a guess, not a previous frame: no pull toward it, no rate limit
                (0.0, self.config.first_frame_iterations, None)
            } else {
                let dt = frames.times[k] - frames.times[k - 1];
                let rate = self.config.velocity_limited.then_some(dt);
                (self.config.smoothing, self.config.max_iterations, rate)
            };
            let weights = self.config.weights;
            let (q, its) = self.solve(&targets, weights, &previous, smoothing, limit, rate)?;
            for j in 0..nv {
                postures[(k, j)] = q[j];
            }
            let at = self.tracked_positions(&q)?;
            robot.elbow.push(at[0]);
            robot.wrist.push(at[1]);
            robot.fingertip.push(at[2]);
            iterations.push(its);
            previous = q;
        }
        if let Some(trial_ik) = self.config.trial_ik {
            let targets: Vec<FrameTargets> = (0..n)
                .map(|k| [human.elbow[k], human.wrist[k], human.fingertip[k]])
                .collect();
            let free: Vec<usize> = (0..nv)
                .filter(|j| !self.held.iter().any(|(h, _)| h == j))
                .collect();
            let w = self.config.weights;
            let mut problem = TrialProblem {
                model: self.model,
                data: &mut self.data,
                tracked: self.tracked,
                weights: [w.elbow, w.wrist, w.fingertip],
                free: &free,
                dt: 1.0 / rate_hz,
            };
            problem.refine(&targets, &mut postures, &trial_ik)?;
            robot = TrackedPaths::default();
            let mut q = vec![0.0; nv];
            for k in 0..n {
                for (j, x) in q.iter_mut().enumerate() {
                    *x = postures[(k, j)];
                }
                self.model.clamp_to_limits(&mut q);
                for (j, x) in q.iter().enumerate() {
                    postures[(k, j)] = *x;
                }
                let at = self.tracked_positions(&q)?;
                robot.elbow.push(at[0]);
                robot.wrist.push(at[1]);
                robot.fingertip.push(at[2]);
            }
        }
        Ok(Retargeted {
            trial: trial.clone(),
            mapping,
            times: frames.times.clone(),
            postures,
            human,
            robot,
            iterations,
        })
    }

    /// The zero-phase low-pass at `cutoff_hz` for frames at `rate_hz` (`None` when no cutoff is
    /// configured). The rate is the trial's mean frame rate, `(n − 1) / t_last` (the shipped trials
    /// are at 100 Hz).
    ///
    /// # Errors
    /// [`DemosError::BadCutoff`] if the cutoff is not below the trial's Nyquist frequency.
    fn filter(
        &self,
        trial: &TrialInfo,
        cutoff_hz: Option<f64>,
        rate_hz: f64,
    ) -> Result<Option<ZeroPhaseLowpass>, DemosError> {
        let Some(cutoff_hz) = cutoff_hz else {
            return Ok(None);
        };
        ZeroPhaseLowpass::new(cutoff_hz, rate_hz)
            .map(Some)
            .ok_or_else(|| DemosError::BadCutoff {
                trial: trial.name.clone(),
                cutoff_hz,
                rate_hz,
            })
    }
}
