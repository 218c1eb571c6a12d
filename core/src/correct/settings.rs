//! What a correction weighs and how it searches the hand weight ([`CorrectionSettings`]), and what
//! it returns ([`Correction`]).

use crate::motion::Trajectory;

/// `β` of the anchored problem ([`crate::evolve::HandAnchor`]) and of the evolution's correction
/// ([`CorrectionSettings::EVOLUTION`]), (N·m·s²/rad)²: `√β` = 0.1 kg·m².
pub const ACCELERATION_PENALTY: f64 = 0.1;

/// Smooth corrections per joint in the evolution (`φ_0 … φ_2`: polynomials of degree 6 to 8).
pub const CORRECTION_FUNCTIONS: usize = 3;
/// Smooth corrections per joint of a request's correction (`φ_0 … φ_5`, up to degree 11). On
/// LOSO `default.json` and the 4 unseen people at a 3.5 mm band (docs/RESULTS.md): 4, 5, 6
/// functions gave 0.779×, 0.779×, 0.775× the quintic's torque on LOSO and 0.817×, 0.810×, 0.807×
/// on the unseen people, every answer optimised with 6; with 7 and 8, 3 and 9 of the 36 LOSO
/// answers were rougher than the bound and kept the synthesis. In the evolution four made
/// rougher primitives.
pub const REQUEST_CORRECTION_FUNCTIONS: usize = 6;
/// The most functions a correction can use (the size of the table of `φ_m`).
pub const MAX_CORRECTION_FUNCTIONS: usize = 6;
/// Hand weights tried by [`BandSearch::Ladder`], weak to strong, N·m per metre of hand deviation,
/// on the default robot: the first whose optimum is inside the band is returned. Times
/// [`CorrectionSettings::weight_scale`] (relative to the torque: the weight that holds a hand at a
/// given distance balances the torque's gradient, which grows with the cost; on the Panda the
/// fixed ladder ended at 200–400 after four to six solves, × 8 it gave the same database with 3.4×
/// fewer iterations).
pub const CORRECTION_WEIGHTS: [f64; 7] = [25.0, 50.0, 100.0, 200.0, 400.0, 1600.0, 6400.0];
/// The weights `γ` a request's correction tries, in order ([`CorrectionSettings::REQUEST`]:
/// `½γ∫‖q⃛‖²dt` in place of the evolution's acceleration term), (N·m·s³/rad)². The stage
/// (`generate::optimize`) returns the first correction as smooth as the primitives (acceleration
/// roughness and derivative agreement), so `γ` need not be large for the few reaches whose
/// correction turns fast: before this retry, at 1e-5 one or two of the 36 LOSO answers missed the
/// 3 % derivative agreement by 0.04–0.11 % and kept the synthesis.
///
/// The first, 1e-5, is the LOSO `default.json` torque minimum of the retrying search at a 3.5 mm
/// band (6e-6, 8e-6, 1e-5, 1.2e-5, 1.5e-5, 2e-5, 3e-5: 0.770×, 0.770×, 0.764×, 0.765×, 0.768×,
/// 0.771×, 0.775× the quintic's torque, every answer optimised, roughness ≤ 0.19); its answers'
/// squared jerk is 7× the people's (3e-5: 4.6×). The rule is LOSO's alone; the 4 unseen
/// people's figures are in docs/RESULTS.md. Earlier, with the ladder's search, 3e-5 had been
/// chosen as the smallest with the jerk within 5× the people's; with the evolution's `½β∫‖q̈‖²dt`, β = 0.1 is not small at the
/// margin (the penalised optimum cost more than the synthesis on 17 of 36 reaches at a 5 mm band)
/// and smaller β bought torque with more jerk than the jerk term does. The evolution keeps its
/// β = 0.1: evolved with β = 0.003 the database's answers were farther from people (LOSO 33.8
/// against 27.6 mm) and no cheaper.
pub const REQUEST_JERK_PENALTIES: [f64; 3] = [1e-5, 3e-5, 1e-4];
/// The first of [`REQUEST_JERK_PENALTIES`]: the `γ` of [`CorrectionSettings::REQUEST`].
pub const REQUEST_JERK_PENALTY: f64 = REQUEST_JERK_PENALTIES[0];

/// Gauss–Legendre nodes of a request's torque and hand integrals
/// ([`CorrectionSettings::dynamics_nodes`]; the coarse solve before, half as many). Against the
/// 51 knots of every second knot: `profile_loop optimize 36` 40.2 → 26.1 M instructions a
/// request (callgrind); LOSO `default.json` / `human.json` with `--optimize` 29.08 mm / 0.763× the
/// quintic's torque both, and 24.46 / 0.852× → 24.44 / 0.858×; the 4 unseen people 0.884× and
/// 0.801× both (8 people's database, evolved). 12, 16 and 24 nodes: 31.2, 28.2 and 28.0 M
/// instructions (the solve's path, not the nodes, decides); 12 to 32 nodes, the LOSO torques
/// within 1.3 % of these, without a trend (docs/RESULTS.md).
pub const REQUEST_DYNAMICS_NODES: usize = 20;

/// How [`super::correct_in_band`] weighs smoothness and searches the hand weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionSettings {
    /// Smooth corrections per joint, 1 to [`MAX_CORRECTION_FUNCTIONS`].
    pub functions: usize,
    /// What decides what the torque leaves undecided: `½β∫‖q̈‖²dt` or `½γ∫‖q⃛‖²dt`.
    pub smoothing: Smoothing,
    /// How the hand weight is found.
    pub search: BandSearch,
    /// The objective's integrals on every `knot_stride`-th knot of the grid (trapezoid rule of
    /// `100 / knot_stride` intervals; a divisor of 100, else 1). The result is measured on every
    /// knot. A request uses 2: half the dynamics per evaluation, and on the LOSO reaches the same
    /// torque (7.299 against 7.305 on every knot) and hand distance to 0.01 mm; 4 let the
    /// jerk grow 5 % and the roughness toward its bound (docs/RESULTS.md).
    pub knot_stride: usize,
    /// Where the torque and hand integrals are taken, the rows that need the dynamics: 0 on the
    /// knots with rows (as the smoothness and the limits always are), `n > 0` on `n`
    /// Gauss–Legendre nodes of the spline between the knots (at most 64). A request uses
    /// [`REQUEST_DYNAMICS_NODES`].
    pub dynamics_nodes: usize,
    /// The hand weights of [`BandSearch::Ladder`] ([`CORRECTION_WEIGHTS`]) and the limit weight
    /// are times this: √ of the robot's torque scale ([`crate::evolve::torque_scale`]), since the
    /// torque residuals they are weighed against grow with √(cost); 1 on the default robot.
    pub weight_scale: f64,
    /// The fraction of the band a [`BandSearch::InStep`] solve aims at: [`EDGE_TARGET`] for a
    /// request, [`EVOLUTION_EDGE_TARGET`] for the evolution.
    pub edge_target: f64,
    /// How a [`BandSearch::InStep`] solve rounds its dense linear algebra (the ladder's solver
    /// always as [`Kernels::Nalgebra`]).
    pub kernels: Kernels,
    /// The least Levenberg–Marquardt damping of a [`BandSearch::InStep`] solve that follows a
    /// coarse one, after its first accepted step: [`REQUEST_FINE_DAMPING_FLOOR`] for a request,
    /// 0 (none) for the evolution.
    pub fine_damping_floor: f64,
}

/// [`CorrectionSettings::fine_damping_floor`] of a request. The solve on the request's grid
/// starts at the coarse solve's optimum with a damping of 1e-4, and its first, nearly
/// Gauss–Newton step gains what the finer grid adds; left to fall below about 1e-2 after it, the
/// next steps' linearised hand overshoots the band 2 to 60 times over (the fingertip's path is
/// curved in the arm's redundancy) and they are rejected three or four at a time. With the floor
/// `profile_loop optimize 36` takes 18.2 M instructions a request, 20.0 M without (622 trial
/// points in the 72 corrections of its run against 834), LOSO `--optimize` the same to four
/// digits (docs/RESULTS.md, "Evolution that keeps the human" (13)).
pub const REQUEST_FINE_DAMPING_FLOOR: f64 = 1e-2;

/// The dense kernels of a [`BandSearch::InStep`] solve: its normal equations and the Cholesky
/// solves of its weight search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernels {
    /// nalgebra's operations in their order (`correct::solver`): the evolution's, so that its
    /// databases rebuild byte for byte.
    Nalgebra,
    /// Fused multiply-adds in vector tiles, and the smoothness rows' constant block of the normal
    /// equations summed once a solve (`correct::fused`): a request's. The same optimum to
    /// rounding: `profile_loop optimize 36` 20.9 M instructions a request (23.8 M with
    /// [`Self::Nalgebra`]), LOSO `--optimize` the same figures to four digits on the default
    /// robot and the five public ones, the golden answers within 1e-9 (docs/RESULTS.md,
    /// "Evolution that keeps the human" (9)).
    Fused,
}

/// How [`super::correct_in_band`] finds the hand weight that holds the optimum in the band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BandSearch {
    /// A solve per weight of [`CORRECTION_WEIGHTS`], weak to strong, each from `z = 0` (the start
    /// motion), until the optimum is inside: the first inside is returned.
    Ladder,
    /// One solve whose every Gauss–Newton step takes the weight that puts its linearised hand
    /// distance on [`EDGE_TARGET`] of the band (`edge.rs`). Exact when the start's ends are the
    /// anchor's (a request: the anchor is the start's own hand path), as the band is then the
    /// plain RMS distance.
    InStep,
}

/// The fraction of the band a [`BandSearch::InStep`] solve aims at. The linear model's hand
/// distance is the real one only at convergence: a step aimed at the edge lands up to 5 % beyond
/// it, and a point outside the band may not stop the solve. At 0.995 the LOSO requests took 8.5
/// accepted steps, at 0.95 6.2 (docs/RESULTS.md); the request's band is a bound, and what the
/// answer used of it is returned (`provenance.path_deviation_mm`).
pub const EDGE_TARGET: f64 = 0.95;

/// The fraction of the band the evolution's [`BandSearch::InStep`] solves aim at (the robots
/// heavier or smaller than the default, `evolve::evolution_correction`; the default robot's
/// ladder does not use it). An offspring is made once, offline, and the band binds there: its
/// torque falls as far as the hand may move. Six generations with β relative to the robot
/// (`evolve::evolution_correction`), against 0.95: iiwa 9.78 → 10.01 %, Panda 10.62 → 11.89 %,
/// UR5 10.46 → 10.93 %, Talos 12.35 → 13.26 %, iCub 10.70 → 10.74 %; 0.995 saved the iiwa
/// 10.04 % for 8 % more time (docs/RESULTS.md, "History of the figures above").
pub const EVOLUTION_EDGE_TARGET: f64 = 0.98;

/// The smoothness term of a correction's objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Smoothing {
    /// `½β∫‖q̈‖²dt`, β in (N·m·s²/rad)².
    Acceleration(f64),
    /// `½γ∫‖q⃛‖²dt`, γ in (N·m·s³/rad)²; the jerk of the knots is `D1·D2` of the path.
    Jerk(f64),
}

impl CorrectionSettings {
    /// The genetic operator's second step: the anchored operator's `β`, the weight ladder alone
    /// (on another robot than the default, [`Self::with_torque_scale`] of it).
    pub const EVOLUTION: Self = Self {
        functions: CORRECTION_FUNCTIONS,
        smoothing: Smoothing::Acceleration(ACCELERATION_PENALTY),
        search: BandSearch::Ladder,
        knot_stride: 1,
        dynamics_nodes: 0,
        weight_scale: 1.0,
        edge_target: EVOLUTION_EDGE_TARGET,
        kernels: Kernels::Nalgebra,
        fine_damping_floor: 0.0,
    };
    /// `optimize: true`: [`REQUEST_CORRECTION_FUNCTIONS`], [`REQUEST_JERK_PENALTY`], the weight
    /// chosen in every step ([`BandSearch::InStep`]), the smoothness and limits on every second
    /// knot and the torque and hand on [`REQUEST_DYNAMICS_NODES`] Gauss–Legendre nodes.
    pub const REQUEST: Self = Self {
        functions: REQUEST_CORRECTION_FUNCTIONS,
        smoothing: Smoothing::Jerk(REQUEST_JERK_PENALTY),
        search: BandSearch::InStep,
        knot_stride: 2,
        dynamics_nodes: REQUEST_DYNAMICS_NODES,
        weight_scale: 1.0,
        edge_target: EDGE_TARGET,
        kernels: Kernels::Fused,
        fine_damping_floor: REQUEST_FINE_DAMPING_FLOOR,
    };

    /// These settings on a robot whose reaches cost `torque_scale` times the default robot's
    /// ([`crate::evolve::torque_scale`]): the hand and limit weights times `√torque_scale`.
    #[must_use]
    pub fn with_torque_scale(self, torque_scale: f64) -> Self {
        Self {
            weight_scale: self.weight_scale * torque_scale.sqrt(),
            ..self
        }
    }
}

/// Weight of the limit penalty on the default robot, N·m per rad (and per rad/s): a violation
/// costs as much torque as 10³ N·m per radian, so the optimum stays inside, and the check after it
/// makes sure. Times [`CorrectionSettings::weight_scale`] (relative to the torque: the excess at
/// the optimum goes as the torque gradient over the weight², so a fixed weight let the Panda's
/// corrections end beyond a limit and 24 of its 36 first offspring be refused).
pub(super) const LIMIT_WEIGHT: f64 = 1e3;
/// The penalty starts this far inside a joint's position limits, rad.
pub(super) const LIMIT_MARGIN: f64 = 1e-3;
/// The penalty starts at this fraction of a joint's velocity limit.
pub(super) const VELOCITY_MARGIN: f64 = 0.95;

/// The result of [`super::correct_in_band`].
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    /// The corrected motion (the start's boundary conditions and duration).
    pub trajectory: Trajectory,
    /// Its torque cost `½∫‖τ‖²dt` on the knots (N²·m²·s).
    pub cost: f64,
    /// The start's torque cost on the knots.
    pub initial_cost: f64,
    /// Chord-removed RMS distance of its fingertip path to the anchor, mm.
    pub path_deviation_mm: f64,
    /// The hand weight of the returned optimum, N·m/m.
    pub weight: f64,
    /// Whether it is inside the band and within the joint and velocity limits.
    pub feasible: bool,
    /// Gauss–Newton iterations over every weight tried.
    pub iterations: usize,
}
