//! Stage 1, the request: its types, its stated bounds and the validation of its own numbers.

use serde::{Deserialize, Serialize};

use super::GenerateError;
use crate::database::{Database, Primitive};
use crate::robot::RobotModel;

/// The stated bounds of a request (also what the OpenAPI document and the error messages say).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RequestLimits {
    /// Shortest allowed duration, seconds.
    pub min_duration: f64,
    /// Longest allowed duration, seconds.
    pub max_duration: f64,
    /// Lowest allowed output rate, hertz.
    pub min_rate_hz: f64,
    /// Highest allowed output rate, hertz.
    pub max_rate_hz: f64,
    /// Output rate when the request gives none, hertz.
    pub default_rate_hz: f64,
    /// Most trajectory points one answer may hold.
    pub max_points: usize,
    /// Largest accepted reach error ‖FK(q(T)) − target‖ after IK, metres.
    pub reach_tolerance: f64,
}

/// The hand band of `optimize: true` when the request gives none, mm, around the synthesised
/// motion's hand path (not the human ancestor's, as the evolution's band is): on the
/// leave-one-subject-out reaches of `default.json` 3.4 is the largest band, in steps of 0.1 mm,
/// that keeps the optimised hand within 1.05× the ProMP peer's distance to people (3.5: 1.0505×,
/// 3.4: 1.048×; docs/RESULTS.md, the `optimize` tables and the trade-off). On another robot the
/// default is this times the answering database's length scale ([`default_optimize_band_mm`]).
pub const DEFAULT_OPTIMIZE_BAND_MM: f64 = 3.4;

/// The hand band of `optimize: true` when the request gives none, on `database`, mm:
/// [`DEFAULT_OPTIMIZE_BAND_MM`] times [`Database::length_scale`] (its people's reaching space over
/// the default robot's, to a power of two), the rule of the evolution's band, so that the band is
/// the same share of the people's reaching space on every robot: 3.4 mm on every database of the
/// default robot, 6.8 on the Panda's, the UR5's and the iiwa's, 1.7 on iCub's. The database is
/// the one the request is answered from (an evaluation that answers from folds takes its whole
/// database's, `quality::LosoOptions::for_database`). On the leave-one-subject-out reaches, against
/// the absolute 3.4 mm (docs/RESULTS.md, the history of "Your robot"): torque × quintic, human / evolved
/// database, Panda 0.95 / 0.89 → 0.94 / 0.88, UR5 1.11 / 1.05 → 1.10 / 1.04, iiwa 1.04 / 0.97 →
/// 1.03 / 0.96, iCub 0.78 / 0.76 → 0.80 / 0.77, the hand within 1.6 mm of the 3.4 mm band's.
#[must_use]
pub fn default_optimize_band_mm(database: &Database) -> f64 {
    DEFAULT_OPTIMIZE_BAND_MM * database.length_scale()
}

/// Largest accepted `max_path_deviation_mm`, mm (as for `POST /evolve`).
pub const MAX_BAND_MM: f64 = 1000.0;

/// The bounds every request is checked against.
pub const LIMITS: RequestLimits = RequestLimits {
    min_duration: 0.2,
    max_duration: 10.0,
    min_rate_hz: 1.0,
    max_rate_hz: 1000.0,
    default_rate_hz: 100.0,
    max_points: 10_001,
    reach_tolerance: 1e-3,
};

/// A start state: positions and (optionally) velocities, one per joint in base-to-tip order.
///
/// Read as serde derives it (an object with `positions` and an optional `velocities`, unknown
/// fields refused; or serde's sequence form of a struct, `[positions, velocities]`), except that a
/// bare array of numbers, a common mistake for `{"positions": [...]}`, is refused saying so
/// instead of with serde's `start[0]: invalid type: integer, expected a sequence`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartState {
    /// Joint positions, rad.
    pub positions: Vec<f64>,
    /// Joint velocities, rad/s (zero when absent).
    pub velocities: Option<Vec<f64>>,
}

/// What a bare array for a start state is told.
const START_IS_AN_OBJECT: &str = "expected an object {\"positions\": [...]} with an optional \
     \"velocities\": [...] (one value per joint, base to tip), not a bare array of numbers";

/// [`StartState`]'s object form, as serde derives it: [`StartState`]'s `Deserialize` reads an
/// object through it, with the derived messages.
#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename = "StartState")]
struct StartFields {
    positions: Vec<f64>,
    velocities: Option<Vec<f64>>,
}

impl<'de> Deserialize<'de> for StartState {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(StartVisitor)
    }
}

struct StartVisitor;

impl<'de> serde::de::Visitor<'de> for StartVisitor {
    type Value = StartState;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("struct StartState")
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<StartState, A::Error> {
        let fields = StartFields::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
        Ok(StartState {
            positions: fields.positions,
            velocities: fields.velocities,
        })
    }

    /// The derived sequence form, `[positions, velocities]`, whose first element is the
    /// positions' array: a number there is a bare array of positions.
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<StartState, A::Error> {
        use serde::de::Error as _;
        let length = || A::Error::invalid_length(0, &"struct StartState with 2 elements");
        let positions = match seq.next_element::<FirstElement>()?.ok_or_else(length)? {
            FirstElement::Positions(positions) => positions,
            FirstElement::Number => return Err(A::Error::custom(START_IS_AN_OBJECT)),
        };
        let velocities = seq
            .next_element::<Option<Vec<f64>>>()?
            .ok_or_else(|| A::Error::invalid_length(1, &"struct StartState with 2 elements"))?;
        Ok(StartState {
            positions,
            velocities,
        })
    }
}

/// The first element of a start state's sequence form: the positions (as `Vec<f64>` reads them,
/// with its messages), or a number.
enum FirstElement {
    Positions(Vec<f64>),
    Number,
}

impl<'de> Deserialize<'de> for FirstElement {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct FirstVisitor;
        // every other kind of value is refused as `Vec<f64>` refuses it: "expected a sequence"
        impl<'de> serde::de::Visitor<'de> for FirstVisitor {
            type Value = FirstElement;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a sequence")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                seq: A,
            ) -> Result<Self::Value, A::Error> {
                Vec::deserialize(serde::de::value::SeqAccessDeserializer::new(seq))
                    .map(FirstElement::Positions)
            }
            fn visit_i64<E: serde::de::Error>(self, _: i64) -> Result<Self::Value, E> {
                Ok(FirstElement::Number)
            }
            fn visit_u64<E: serde::de::Error>(self, _: u64) -> Result<Self::Value, E> {
                Ok(FirstElement::Number)
            }
            fn visit_f64<E: serde::de::Error>(self, _: f64) -> Result<Self::Value, E> {
                Ok(FirstElement::Number)
            }
        }
        deserializer.deserialize_any(FirstVisitor)
    }
}

/// One generation request (the body of `POST /generate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateRequest {
    /// Reach target, metres, robot base frame.
    pub target: [f64; 3],
    /// Time horizon T, seconds; default: the distance-weighted mean of the selected primitives'.
    pub duration: Option<f64>,
    /// Output sampling rate, hertz; default [`LIMITS`]`.default_rate_hz`.
    pub rate_hz: Option<f64>,
    /// Start state; default: the database's rest posture at rest.
    pub start: Option<StartState>,
    /// Joint velocities at T, rad/s; default zero.
    pub end_velocities: Option<Vec<f64>>,
    /// Run the torque-aware correction on this one motion (tens of milliseconds), with the
    /// fingertip held within `max_path_deviation_mm` of the synthesised motion's.
    #[serde(default)]
    pub optimize: bool,
    /// With `optimize`: the band (chord-removed RMS fingertip distance to the synthesised motion,
    /// mm) the optimised hand stays within; default [`default_optimize_band_mm`] (3.4 mm on the
    /// default robot). Ignored without
    /// `optimize`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_path_deviation_mm: Option<f64>,
    /// How the path is drawn from the selection's principal components; default `conditioned`.
    #[serde(default)]
    pub synthesis: SynthesisMode,
}

/// How a motion is synthesised from the selection's principal components.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SynthesisMode {
    /// The PCA as a Gaussian prior: every component the selection supports, the boundary
    /// conditions met by the coefficients of least prior-weighted norm (the default).
    #[default]
    Conditioned,
    /// The paper's eq. 5: three components and an offset, solved exactly (4×4 per joint), one
    /// component fewer wherever a path leaves its joint limits.
    Eq5,
}

impl std::str::FromStr for SynthesisMode {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "conditioned" => Ok(SynthesisMode::Conditioned),
            "eq5" => Ok(SynthesisMode::Eq5),
            other => Err(format!(
                "unknown synthesis mode {other:?}: use conditioned or eq5"
            )),
        }
    }
}

impl SynthesisMode {
    /// The name used in requests and provenance.
    pub fn as_str(self) -> &'static str {
        match self {
            SynthesisMode::Conditioned => "conditioned",
            SynthesisMode::Eq5 => "eq5",
        }
    }
}

impl GenerateRequest {
    /// A request with only a target; everything else takes its default.
    pub fn to_target(target: [f64; 3]) -> Self {
        GenerateRequest {
            target,
            duration: None,
            rate_hz: None,
            start: None,
            end_velocities: None,
            optimize: false,
            max_path_deviation_mm: None,
            synthesis: SynthesisMode::default(),
        }
    }

    /// The request that asks for a recorded reach again: its target (condition) and duration, the
    /// real reach's start posture and velocities and its end velocities
    /// ([`Primitive::real_samples`]); everything else takes its default. What the evaluations ask
    /// of a held-out reach (`quality::held_out_request`, with their `optimize` and band) and what
    /// the evolution's answers rule asks of each primitive.
    #[must_use]
    pub fn replaying(reach: &Primitive) -> Self {
        let real = reach.real_samples();
        let duration = reach.trajectory().duration();
        let (v0, vf) = crate::motion::end_velocities(real, duration);
        GenerateRequest {
            duration: Some(duration),
            start: Some(StartState {
                positions: real.row(0).iter().copied().collect(),
                velocities: Some(v0),
            }),
            end_velocities: Some(vf),
            ..Self::to_target(reach.condition())
        }
    }
}

/// Number of output samples for T seconds at `rate_hz`: `t_k = k / rate` for `k = 0..=⌊T·rate⌋`,
/// then `T` itself, unless the last grid time is within a millionth of a period of `T` (then that
/// one becomes `T`) — the rule of [`crate::motion::Trajectory::output_times`].
pub fn point_count(duration: f64, rate_hz: f64) -> usize {
    let whole = (duration * rate_hz).floor();
    let gap = duration - whole / rate_hz;
    if gap <= 1e-6 / rate_hz && whole > 0.0 {
        whole as usize + 1
    } else {
        whole as usize + 2
    }
}

/// Checks finiteness, dimensions, ranges and limits of the request's own numbers.
///
/// # Errors
/// The first [`GenerateError`] found, naming the field and what is allowed.
pub fn validate(model: &RobotModel, request: &GenerateRequest) -> Result<(), GenerateError> {
    let nv = model.nv();
    for (i, &v) in request.target.iter().enumerate() {
        finite(&format!("target[{i}]"), v)?;
    }
    if let Some(t) = request.duration {
        finite("duration", t)?;
        if !(LIMITS.min_duration..=LIMITS.max_duration).contains(&t) {
            return Err(GenerateError::DurationOutOfRange {
                value: t,
                min: LIMITS.min_duration,
                max: LIMITS.max_duration,
            });
        }
    }
    if let Some(r) = request.rate_hz {
        finite("rate_hz", r)?;
        if !(LIMITS.min_rate_hz..=LIMITS.max_rate_hz).contains(&r) {
            return Err(GenerateError::RateOutOfRange {
                value: r,
                min: LIMITS.min_rate_hz,
                max: LIMITS.max_rate_hz,
            });
        }
    }
    if let Some(band) = request.max_path_deviation_mm
        && !(band.is_finite() && band > 0.0 && band <= MAX_BAND_MM)
    {
        return Err(GenerateError::BandOutOfRange {
            value: band,
            max: MAX_BAND_MM,
        });
    }
    let names = model.joint_names();
    let velocity_limits = model.velocity_limits();
    if let Some(start) = &request.start {
        vector("start.positions", &start.positions, nv)?;
        let (lower, upper) = (model.lower_limits(), model.upper_limits());
        for (j, &q) in start.positions.iter().enumerate() {
            if q < lower[j] || q > upper[j] {
                return Err(GenerateError::StartOutsideLimits {
                    joint: names[j].clone(),
                    value: q,
                    lower: lower[j],
                    upper: upper[j],
                });
            }
        }
        if let Some(v) = &start.velocities {
            vector("start.velocities", v, nv)?;
            for (j, &qd) in v.iter().enumerate() {
                if qd.abs() > velocity_limits[j] {
                    return Err(GenerateError::StartVelocityOutOfRange {
                        joint: names[j].clone(),
                        value: qd,
                        limit: velocity_limits[j],
                    });
                }
            }
        }
    }
    if let Some(v) = &request.end_velocities {
        vector("end_velocities", v, nv)?;
        for (j, &qd) in v.iter().enumerate() {
            if qd.abs() > velocity_limits[j] {
                return Err(GenerateError::EndVelocityOutOfRange {
                    joint: names[j].clone(),
                    value: qd,
                    limit: velocity_limits[j],
                });
            }
        }
    }
    Ok(())
}

fn finite(field: &str, value: f64) -> Result<(), GenerateError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(GenerateError::NonFinite {
            field: field.to_owned(),
            value,
        })
    }
}

fn vector(field: &str, values: &[f64], nv: usize) -> Result<(), GenerateError> {
    if values.len() != nv {
        return Err(GenerateError::Dimension {
            field: field.to_owned(),
            expected: nv,
            got: values.len(),
        });
    }
    for (i, &v) in values.iter().enumerate() {
        finite(&format!("{field}[{i}]"), v)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The start state as serde derives it, which [`StartState`] reads as, but for a bare array.
    mod derived {
        #[derive(Debug, PartialEq, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct StartState {
            pub positions: Vec<f64>,
            pub velocities: Option<Vec<f64>>,
        }
    }

    #[derive(serde::Deserialize)]
    struct Body<S> {
        start: Option<S>,
    }

    /// `{"start": start}` read as the service reads a body: the error with the value's path.
    fn read<S: serde::de::DeserializeOwned>(start: &str) -> Result<Option<S>, String> {
        let body = format!(r#"{{"start": {start}}}"#);
        let mut de = serde_json::Deserializer::from_str(&body);
        serde_path_to_error::deserialize::<_, Body<S>>(&mut de)
            .map(|b| b.start)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_start_state_reads_as_serde_derives_it() {
        let accepted = [
            r#"{"positions": [0.1, -0.2]}"#,
            r#"{"velocities": [1, 2], "positions": [0.1, -0.2]}"#,
            r#"{"positions": [0.1], "velocities": null}"#,
            "null",
            "[[0.1, -0.2], null]",
            "[[0.1], [3]]",
        ];
        for start in accepted {
            let ours = read::<StartState>(start).expect(start);
            let theirs = read::<derived::StartState>(start).expect(start);
            assert_eq!(
                ours.map(|s| (s.positions, s.velocities)),
                theirs.map(|s| (s.positions, s.velocities)),
                "{start}"
            );
        }
        let refused = [
            r#"{"positions": [0], "colour": 1}"#,
            r#"{"velocities": [0]}"#,
            r#"{"positions": [0], "positions": [1]}"#,
            r#"{"positions": ["a"]}"#,
            r#"{"positions": 0}"#,
            "5",
            r#""here""#,
            "true",
            r#"["a"]"#,
            "[null]",
            r#"[{"positions": [0]}]"#,
            r#"[[0.1, "a"]]"#,
            "[]",
            "[[0.1]]",
            "[[0.1], null, 3]",
        ];
        // the same words, path and position; only a map inside the sequence form is refused one
        // column on (after serde_json has read its `{`)
        let words = |e: &str| e.split(" at line 1 column").next().unwrap().to_owned();
        for start in refused {
            let ours = read::<StartState>(start).expect_err(start);
            let theirs = read::<derived::StartState>(start).expect_err(start);
            if start.starts_with("[{") {
                assert_eq!(words(&ours), words(&theirs), "{start}");
            } else {
                assert_eq!(ours, theirs, "{start}");
            }
        }
    }

    #[test]
    fn a_bare_array_of_positions_is_refused_saying_start_is_an_object() {
        for start in ["[0, 0, 0, 0, 0, 0, 0]", "[-0.5, 1.5]", "[1e-3]"] {
            let e = read::<StartState>(start).expect_err(start);
            assert!(
                e.starts_with(r#"start: expected an object {"positions": [...]} with an optional "velocities": [...]"#),
                "{e}"
            );
            assert!(
                e.contains("not a bare array") && e.contains("line 1 column"),
                "{e}"
            );
        }
    }
}
