//! The velocity limits of an answer, on the whole motion (not only at its start and end): the exact
//! peak of each joint's spline velocity, and, when even the most conservative synthesis of a
//! joint exceeds its URDF velocity limit, the smallest smooth change of its path that brings it
//! under (and keeps it inside its position limits).
//!
//! **The peak.** On each grid interval the not-a-knot cubic spline's slope `f′` is a quadratic
//! whose derivative `f″` is linear, so `max |f′|` over the interval is at one of its knots or where
//! `f″` crosses zero ([`peak_velocity`]); every output rate's samples are points of this spline,
//! so a motion under its limit here is under it at 100, 500 or 1000 Hz. O(N) per joint.
//!
//! **The correction** ([`slow_down`]), as [`super::limits`]' for the position limits: a change `δ`
//! on the 101-knot grid with `δ_0 = δ_N = 0` and both end slopes unchanged, of least
//!
//! `∫ δ‴(s)² ds + λ ∫ δ(s)² ds`   (normalised time, λ = [`super::limits::CLOSENESS`]),
//!
//! with every interior knot's slope `|f′_k + (D1 δ)_k| ≤ (1 − m_k) · v_max · T` (the margin
//! `m_k` = [`VELOCITY_MARGIN`] in the middle, tapering as `(s/σ)²` to 0 at the ends, σ =
//! [`super::limits::MARGIN_TAPER`], so an end velocity on the limit is still met) and every
//! interior knot inside the position limits less [`super::limits::LIMIT_MARGIN`] (tapered the
//! same way). A strictly convex quadratic programme, solved by the position limits' active set
//! (`limits::least_jerk_change`, most violated constraint first, from `δ = 0`) with all of its 198
//! constraint rows: the knots' values, then their slopes. The result is checked on the whole
//! spline (exact velocity peak, position at ten points an interval); when it still touches a limit
//! between knots, the margins are doubled, at most [`super::limits::MARGIN_DOUBLINGS`] times.
//!
//! No correction exists when the joint must cover more than `v_max · T` (its end positions differ
//! by more than the limit allows in the duration): then the request is refused with
//! [`super::GenerateError::ExceedsVelocityLimits`] and the shortest duration that is answered.

use super::GenerateError;
use super::limits::{self, LIMIT_MARGIN, MARGIN_DOUBLINGS, Room, least_jerk_change, taper};
use super::plan::Plan;
use super::request::LIMITS;
use crate::motion::{GRID_INTERVALS, GRID_SAMPLES, Interpolant, larger, smaller};
use crate::robot::{self, IkOptions, LIMIT_TOLERANCE, RobotData, RobotModel};

/// Share of the velocity limit kept free in the middle of a corrected motion (2 %): a corrected
/// joint runs at most at 0.98 of its limit there.
pub const VELOCITY_MARGIN: f64 = 0.02;

/// The peak `|q̇|` of one joint's spline over the whole motion, rad/s, and the normalised time
/// where it is reached: exact (module docs). `path` is the joint's `GRID_SAMPLES` knots, `duration`
/// the motion's T in seconds.
///
/// # Panics
/// If `path` is not `GRID_SAMPLES` long (an internal invariant).
pub fn peak_velocity(path: &[f64], duration: f64) -> (f64, f64) {
    let mut slopes = [0.0; GRID_SAMPLES];
    let mut curvatures = [0.0; GRID_SAMPLES];
    Interpolant::grid().derivatives_into(path, &mut slopes, &mut curvatures);
    let (peak, s) = peak_slope(&slopes, &curvatures);
    (peak / duration, s)
}

/// What the whole spline of one joint does between its knots: its exact peak speed and whether
/// it may leave its position limits there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeSpline {
    /// The peak `|q̇|`, rad/s.
    pub peak_velocity: f64,
    /// Where it is reached, normalised time.
    pub peak_time: f64,
    /// Whether the spline may leave `[lower, upper]` between two knots that are inside: on an
    /// interval a cubic departs from its chord by at most `h²/8 · max |f″|` there, so `false`
    /// proves every point inside; `true` asks for [`super::limits::worst_between_knots`].
    pub near_limits: bool,
}

/// The peak speed of one joint's spline and whether it may leave its position limits between
/// knots ([`WholeSpline`]), in one O(N) pass, from its knots `path` and their curvatures
/// (`D2·path`, normalised time, as [`crate::motion::Trajectory::resample_with_curvatures`] gives
/// them: the solve has them from sampling the motion).
///
/// # Panics
/// If `path` or `curvatures` is not `GRID_SAMPLES` long (an internal invariant).
pub fn whole_spline(
    path: &[f64],
    curvatures: &[f64],
    duration: f64,
    lower: f64,
    upper: f64,
) -> WholeSpline {
    let mut slopes = [0.0; GRID_SAMPLES];
    Interpolant::grid().slopes_into(path, curvatures, &mut slopes);
    let (peak, s) = peak_slope(&slopes, curvatures);
    let h = 1.0 / GRID_INTERVALS as f64;
    let near_limits = (0..GRID_INTERVALS).any(|k| {
        // the spline's knots and curvatures are finite: comparisons give `f64::max`'s numbers
        let bulge = h * h / 8.0 * larger(curvatures[k].abs(), curvatures[k + 1].abs());
        larger(path[k], path[k + 1]) + bulge > upper
            || smaller(path[k], path[k + 1]) - bulge < lower
    });
    WholeSpline {
        peak_velocity: peak / duration,
        peak_time: s,
        near_limits,
    }
}

/// Shares of `v_max · T` a joint may travel in a re-planned final posture
/// ([`final_posture_within_speed`]), tried in turn: a smooth motion that starts and ends at rest
/// peaks at about 1.9× its mean speed (the quintic's 15/8), which the correction flattens toward
/// the limit; a smaller share leaves the correction more room but the IK less. On the Panda's
/// leave-one-subject-out reaches (`examples/promises.rs`) 0.5, 0.6, 0.7 alone answered 26, 28, 31
/// of 36; the four in turn answer 34 (human and evolved databases).
pub const TRAVEL_SHARES: [f64; 4] = [0.8, 0.7, 0.6, 0.5];
/// Rounds of [`final_posture_within_speed`]: holding some joints can send others farther.
const TRAVEL_ROUNDS: usize = 3;

/// The plan with a final posture each joint can reach in the duration under its velocity limit,
/// when the solve cannot keep the motion under it from the plan's: every joint whose travel
/// `|q_f − q_0|` exceeds `share` (one of [`TRAVEL_SHARES`]) of `v_max · T` is set to travel that much (in the same
/// direction, a margin inside its position limits) and held, and the IK places the other joints
/// on the target again (from the plan's final posture, pulled toward the same posture as
/// before); repeated while the IK sends another joint that far, at most three rounds. `None` when
/// no joint travels that far, or when the IK with those joints held misses the reach tolerance.
///
/// The IK's final posture is one of many on a redundant arm (pulled toward the neighbours'); a
/// neighbour of another person can end with the base turned far from where this request starts,
/// farther than the joint turns in the duration. A posture nearer the start reaches the same
/// target.
///
/// # Errors
/// `Internal` when a validated robot still breaks the IK.
pub fn final_posture_within_speed(
    model: &RobotModel,
    data: &mut RobotData,
    plan: &Plan,
    share: f64,
) -> Result<Option<Plan>, GenerateError> {
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let velocity_limits = model.velocity_limits();
    let nv = model.nv();
    let target = nalgebra::Vector3::new(plan.target[0], plan.target[1], plan.target[2]);
    let mut final_posture = plan.qf.clone();
    let mut held = vec![false; nv];
    for _ in 0..TRAVEL_ROUNDS {
        let mut changed = false;
        for j in 0..nv {
            let budget = share * velocity_limits[j] * plan.duration;
            let travel = final_posture[j] - plan.q0[j];
            if held[j] || !budget.is_finite() || travel.abs() <= budget {
                continue;
            }
            let margin = LIMIT_MARGIN.min((upper[j] - lower[j]) / 4.0);
            final_posture[j] =
                (plan.q0[j] + budget.copysign(travel)).clamp(lower[j] + margin, upper[j] - margin);
            held[j] = true;
            changed = true;
        }
        if !changed {
            break;
        }
        let mut options = IkOptions::new(final_posture.clone());
        options.preferred = Some(plan.preferred_final.clone());
        options.tolerance = 1e-6;
        options.locked = held.clone();
        let solution = robot::inverse_kinematics(model, data, &target, &options)
            .map_err(|e| GenerateError::internal("solving inverse kinematics", e))?;
        if solution.residual > LIMITS.reach_tolerance {
            return Ok(None);
        }
        final_posture = solution.q;
    }
    if !held.contains(&true) {
        return Ok(None);
    }
    Ok(Some(Plan {
        qf: final_posture,
        ..plan.clone()
    }))
}

/// Step of [`shortest_duration`]'s answer, seconds.
pub const DURATION_STEP: f64 = 0.01;

/// The shortest duration on the [`DURATION_STEP`] grid above `duration` and at most
/// [`LIMITS`]`.max_duration` for which `answers` is true, searched up in factors of 1.1
/// and then bisected (a duration is only reported once `answers` said yes to it; the search
/// assumes that a longer duration of a request answered is answered too, and reports the
/// shortest it saw). `None` when not even the longest allowed duration is answered.
pub fn shortest_duration(duration: f64, mut answers: impl FnMut(f64) -> bool) -> Option<f64> {
    let longest = (LIMITS.max_duration / DURATION_STEP).floor() as u64;
    let steps = |t: f64| ((t / DURATION_STEP).ceil() as u64).min(longest);
    let at = |n: u64| n as f64 / (1.0 / DURATION_STEP).round();
    let mut refused = (duration / DURATION_STEP).floor() as u64;
    let mut answered = None;
    let mut next = steps(duration * 1.1).max(refused + 1);
    while answered.is_none() && next <= longest && next > refused {
        if answers(at(next)) {
            answered = Some(next);
        } else {
            refused = next;
            next = steps(at(next) * 1.1).max(next + 1).min(longest.max(next));
            if refused == longest {
                break;
            }
        }
    }
    let mut answered = answered?;
    while answered - refused > 1 {
        let middle = refused + (answered - refused) / 2;
        if answers(at(middle)) {
            answered = middle;
        } else {
            refused = middle;
        }
    }
    Some(at(answered))
}

/// `max |f′|` and where, from the knot slopes and curvatures of a spline.
fn peak_slope(slopes: &[f64], curvatures: &[f64]) -> (f64, f64) {
    let h = 1.0 / GRID_INTERVALS as f64;
    let mut best = (0.0f64, 0.0f64);
    for (k, d) in slopes.iter().enumerate() {
        if d.abs() > best.0 {
            best = (d.abs(), k as f64 * h);
        }
    }
    for k in 0..GRID_INTERVALS {
        let (a, b) = (curvatures[k], curvatures[k + 1]);
        if a * b < 0.0 {
            // f″ crosses zero at τ inside the interval, where f′ is extreme
            let tau = h * a / (a - b);
            let value = (slopes[k] + 0.5 * a * tau).abs();
            if value > best.0 {
                best = (value, k as f64 * h + tau);
            }
        }
    }
    best
}

/// Brings one joint's path (`GRID_SAMPLES` knots, a motion of `duration` s) under its velocity
/// limit `velocity_limit` (rad/s) and inside `[lower, upper]` by the correction of the module
/// docs; `true` when it did (then `path` is changed: same ends, same end slopes, the whole spline
/// under the velocity limit and inside the position limits), `false` when no correction is made
/// (`path` unchanged).
///
/// # Panics
/// If `path` is not `GRID_SAMPLES` long (an internal invariant).
pub fn slow_down(
    path: &mut [f64],
    duration: f64,
    velocity_limit: f64,
    lower: f64,
    upper: f64,
) -> bool {
    assert_eq!(
        path.len(),
        GRID_SAMPLES,
        "path must have GRID_SAMPLES samples"
    );
    let n = GRID_INTERVALS;
    let limit_slope = velocity_limit * duration;
    let inside = |q: f64| q >= lower - LIMIT_TOLERANCE && q <= upper + LIMIT_TOLERANCE;
    // the ends must be inside, and the joint must not have to cover more than the limit allows
    if !inside(path[0])
        || !inside(path[n])
        || upper < lower
        || !limit_slope.is_finite()
        || (path[n] - path[0]).abs() >= limit_slope
    {
        return false;
    }
    let room = if upper > lower {
        (upper - lower) / 4.0
    } else {
        0.0
    };
    let mut position_margin = LIMIT_MARGIN.min(room);
    let mut velocity_margin = VELOCITY_MARGIN;
    for _ in 0..=MARGIN_DOUBLINGS {
        let Some(delta) = correction(
            path,
            limit_slope,
            velocity_margin,
            lower,
            upper,
            position_margin,
        ) else {
            return false;
        };
        let mut corrected = path.to_vec();
        for (q, d) in corrected[1..n].iter_mut().zip(&delta) {
            *q += d;
        }
        let (peak, _) = peak_velocity(&corrected, duration);
        if peak <= velocity_limit * (1.0 + 1e-12)
            && limits::worst_between_knots(&corrected, lower, upper).is_none()
        {
            path.copy_from_slice(&corrected);
            return true;
        }
        position_margin = (2.0 * position_margin).min(room);
        velocity_margin = (2.0 * velocity_margin).min(0.5);
    }
    false
}

/// The correction's programme ([`least_jerk_change`]) for one joint: every interior
/// knot's value inside the position limits less `position_margin`, and its slope under
/// `(1 − velocity_margin)` of `limit_slope` (both margins tapered to 0 at the ends); `δ` on the
/// interior knots, or `None` when the solve does not settle.
fn correction(
    path: &[f64],
    limit_slope: f64,
    velocity_margin: f64,
    lower: f64,
    upper: f64,
    position_margin: f64,
) -> Option<Vec<f64>> {
    let mut slopes = [0.0; GRID_SAMPLES];
    let mut curvatures = [0.0; GRID_SAMPLES];
    Interpolant::grid().derivatives_into(path, &mut slopes, &mut curvatures);
    // the rows' rooms: the knots' values, then their slopes
    let interior = 1..GRID_INTERVALS;
    let mut rooms: Vec<Room> = interior
        .clone()
        .map(|k| Room::inside(path[k], lower, upper, position_margin * taper(k)))
        .collect();
    rooms.extend(interior.map(|k| {
        // the margin below the limit, except near an end that itself moves faster than that
        let mut v = limit_slope * (1.0 - velocity_margin);
        if taper(k) < 1.0 {
            let end = if 2 * k < GRID_INTERVALS {
                slopes[0]
            } else {
                slopes[GRID_INTERVALS]
            };
            v = v.max(end.abs().min(limit_slope));
        }
        Room {
            high: v - slopes[k],
            low: v + slopes[k],
            // the solve's round-off on a row held active, well inside the margin
            tolerance: 1e-6 * limit_slope,
        }
    }));
    least_jerk_change(&rooms)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rest-to-rest quintic of `travel` with a fast wiggle of `amplitude` in the middle.
    fn bumpy(amplitude: f64, travel: f64) -> Vec<f64> {
        (0..GRID_SAMPLES)
            .map(|k| {
                let s = k as f64 / GRID_INTERVALS as f64;
                let smooth = travel * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
                smooth + amplitude * (std::f64::consts::PI * s).sin().powi(4) * (6.0 * s).sin()
            })
            .collect()
    }

    #[test]
    fn the_peak_is_exact_between_knots() {
        // a quintic rest-to-rest path of travel 1 peaks at 15/8 at s = 1/2; the exact peak of
        // its spline matches a dense sampling of it
        let path = bumpy(0.0, 1.0);
        let (peak, s) = peak_velocity(&path, 1.0);
        assert!((peak - 1.875).abs() < 1e-4, "{peak}");
        assert!((s - 0.5).abs() < 1e-2, "{s}");
        let interpolant = Interpolant::grid();
        let mut m = vec![0.0; GRID_SAMPLES];
        interpolant.curvatures_into(&path, &mut m);
        let fine: f64 = (0..=20_000)
            .map(|i| interpolant.eval(&path, &m, i as f64 / 20_000.0).1.abs())
            .fold(0.0, f64::max);
        assert!(fine <= peak + 1e-9, "{fine} > {peak}");
        assert!(fine >= peak - 1e-6, "{fine} < {peak}");
    }

    #[test]
    fn a_fast_joint_is_slowed_under_its_limit_with_ends_and_slopes_kept() {
        let mut path = bumpy(0.3, 1.0);
        let before = path.clone();
        let (peak_before, _) = peak_velocity(&path, 1.0);
        let limit = 2.1;
        assert!(peak_before > limit, "{peak_before}");
        assert!(slow_down(&mut path, 1.0, limit, -10.0, 10.0));
        let (peak, _) = peak_velocity(&path, 1.0);
        assert!(peak <= limit, "{peak}");
        let interpolant = Interpolant::grid();
        let (b, a) = (
            interpolant.boundary_functionals(&before),
            interpolant.boundary_functionals(&path),
        );
        assert_eq!((a[0], a[1]), (b[0], b[1]), "end values bit for bit");
        assert!((a[2] - b[2]).abs() < 1e-9 && (a[3] - b[3]).abs() < 1e-9);
    }

    #[test]
    fn a_travel_longer_than_the_limit_allows_is_not_corrected() {
        let mut path = bumpy(0.0, 3.0);
        let before = path.clone();
        assert!(!slow_down(&mut path, 1.0, 2.9, -10.0, 10.0));
        assert_eq!(path, before);
    }

    #[test]
    fn a_slowed_joint_stays_inside_its_position_limits() {
        let mut path = bumpy(0.3, 1.0);
        let upper = path.iter().fold(f64::NEG_INFINITY, |m, &q| m.max(q)) + 0.002;
        assert!(slow_down(&mut path, 1.0, 2.5, -10.0, upper));
        assert!(limits::worst_between_knots(&path, -10.0, upper).is_none());
    }
}
