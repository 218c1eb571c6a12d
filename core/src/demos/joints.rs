//! Importing joint trajectories that were retargeted elsewhere (`evomotion demos import --joints`).
//!
//! Two formats, both in SI units (rad, s, m; base frame of the robot) with one value per robot joint in
//! chain order (`RobotModel::joint_names`, waist included):
//!
//! **JSON** (`.json`):
//! ```json
//! { "joint_names": ["waist_yaw", "r_shoulder_pitch", "..."],
//!   "primitives": [
//!     { "id": "reach_01", "target": [0.35, -0.20, 0.10], "duration": 1.2,
//!       "samples": [[0.0, 0.1, "..."], ["..."]],
//!       "times": [0.0, 0.01, "..."] } ] }
//! ```
//! `joint_names` is optional; when present it must equal the robot's. `samples` holds at least
//! [`MIN_SAMPLES`] postures; without `times` they are equally spaced over `[0, duration]`, with `times`
//! (strictly increasing from 0 to `duration`) they may be at any rate.
//!
//! **CSV** (`.csv`): header `id,time_s,target_x,target_y,target_z,<joint names>` (the joint columns named
//! exactly as the robot's joints, in any order), one row per sample, the rows of one primitive
//! consecutive, `time_s` strictly increasing from 0 (the last time is the duration), the target
//! repeated on every row of a primitive.
//!
//! Each trajectory is resampled onto the normalised grid like a human demonstration (cubic Hermite in
//! time). Its `target` must be within [`TARGET_TOLERANCE`] of the fingertip at the last sample
//! (forward kinematics), which catches joint-order and unit mistakes; the primitive's condition is that
//! fingertip position. Samples must be finite and within the joint limits.

use std::path::Path;

use nalgebra::{DMatrix, Vector3};

use super::DemosError;
use super::dataset::Table;
use super::demonstration::resample_to_grid;
use crate::motion::GRID_SAMPLES;
use crate::robot::{RobotModel, forward_kinematics, frame_position};

/// Fewest samples a user trajectory may have.
pub const MIN_SAMPLES: usize = 4;

/// Largest allowed distance between a trajectory's stated target and its final fingertip, m.
pub const TARGET_TOLERANCE: f64 = 0.01;

/// A user's joint trajectory, validated and resampled.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedTrajectory {
    /// The id given in the file.
    pub id: String,
    /// The stated target, base frame, m.
    pub target: [f64; 3],
    /// The condition: fingertip at the last sample, base frame, m.
    pub condition: [f64; 3],
    /// Duration, s.
    pub duration: f64,
    /// Samples on the normalised grid: `GRID_SAMPLES` × `nv`, rad.
    pub samples: DMatrix<f64>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonFile {
    #[serde(default)]
    joint_names: Option<Vec<String>>,
    primitives: Vec<JsonPrimitive>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonPrimitive {
    id: String,
    target: [f64; 3],
    duration: f64,
    samples: Vec<Vec<f64>>,
    #[serde(default)]
    times: Option<Vec<f64>>,
}

/// One trajectory as read, before validation.
struct RawTrajectory {
    id: String,
    /// Where it is in the file, for errors (e.g. `primitive 3` or `line 12`).
    location: String,
    target: [f64; 3],
    times: Vec<f64>,
    samples: Vec<Vec<f64>>,
}

/// Reads and validates a user joint-trajectory file (format by extension: `.json` or `.csv`).
///
/// # Errors
/// [`DemosError::Io`], [`DemosError::Json`] (with line and column), the CSV errors of the data
/// parser (file and line), or [`DemosError::BadTrajectory`] naming the file, the primitive and what is
/// wrong (sample count, row length, non-finite value, times, joint limits, target mismatch).
pub fn read_joint_file(
    path: &Path,
    model: &RobotModel,
) -> Result<Vec<ImportedTrajectory>, DemosError> {
    let text = std::fs::read_to_string(path).map_err(|source| DemosError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raws = match path.extension().and_then(|e| e.to_str()) {
        Some("json") => parse_json(path, &text, model)?,
        Some("csv") => parse_csv(path, &text, model)?,
        _ => {
            return Err(DemosError::UnknownFormat {
                path: path.to_path_buf(),
            });
        }
    };
    if raws.is_empty() {
        return Err(DemosError::BadTrajectory {
            path: path.to_path_buf(),
            id: String::new(),
            location: "file".into(),
            problem: "no trajectories".into(),
        });
    }
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::with_capacity(raws.len());
    for raw in raws {
        if !seen.insert(raw.id.clone()) {
            return Err(bad(path, &raw, "the id is used twice".into()));
        }
        out.push(validate(path, raw, model)?);
    }
    Ok(out)
}

fn bad(path: &Path, raw: &RawTrajectory, problem: String) -> DemosError {
    DemosError::BadTrajectory {
        path: path.to_path_buf(),
        id: raw.id.clone(),
        location: raw.location.clone(),
        problem,
    }
}

fn parse_json(
    path: &Path,
    text: &str,
    model: &RobotModel,
) -> Result<Vec<RawTrajectory>, DemosError> {
    let file: JsonFile = serde_json::from_str(text).map_err(|e| DemosError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    if let Some(names) = &file.joint_names
        && names.as_slice() != model.joint_names()
    {
        return Err(DemosError::JointNames {
            path: path.to_path_buf(),
            found: names.join(", "),
            expected: model.joint_names().join(", "),
        });
    }
    let mut out = Vec::with_capacity(file.primitives.len());
    for (i, p) in file.primitives.into_iter().enumerate() {
        let location = format!("primitive {}", i + 1);
        let n = p.samples.len();
        let times = match p.times {
            Some(t) => {
                if t.len() != n {
                    return Err(DemosError::BadTrajectory {
                        path: path.to_path_buf(),
                        id: p.id,
                        location,
                        problem: format!("{} times for {n} samples", t.len()),
                    });
                }
                if let Some(&last) = t.last()
                    && (last - p.duration).abs() > 1e-9 * p.duration.abs().max(1.0)
                {
                    return Err(DemosError::BadTrajectory {
                        path: path.to_path_buf(),
                        id: p.id,
                        location,
                        problem: format!("last time {last} s is not the duration {} s", p.duration),
                    });
                }
                t
            }
            None => (0..n)
                .map(|k| p.duration * k as f64 / (n.max(2) - 1) as f64)
                .collect(),
        };
        if !(p.duration.is_finite() && p.duration > 0.0) {
            return Err(DemosError::BadTrajectory {
                path: path.to_path_buf(),
                id: p.id,
                location,
                problem: format!("duration {} s must be positive and finite", p.duration),
            });
        }
        out.push(RawTrajectory {
            id: p.id,
            location,
            target: p.target,
            times,
            samples: p.samples,
        });
    }
    Ok(out)
}

fn parse_csv(
    path: &Path,
    text: &str,
    model: &RobotModel,
) -> Result<Vec<RawTrajectory>, DemosError> {
    let table = Table::parse(path, text)?;
    let c_id = table.column("id")?;
    let c_time = table.column("time_s")?;
    let c_target = [
        table.column("target_x")?,
        table.column("target_y")?,
        table.column("target_z")?,
    ];
    let c_joints = model
        .joint_names()
        .iter()
        .map(|n| table.column(n))
        .collect::<Result<Vec<_>, _>>()?;
    let mut out: Vec<RawTrajectory> = Vec::new();
    for (line, fields) in table.rows() {
        let line = *line;
        let id = fields[c_id].trim().to_string();
        let time = table.number(line, fields, c_time, "time_s")?;
        let mut target = [0.0; 3];
        for (k, name) in ["target_x", "target_y", "target_z"].iter().enumerate() {
            target[k] = table.number(line, fields, c_target[k], name)?;
        }
        let q = c_joints
            .iter()
            .zip(model.joint_names())
            .map(|(&c, name)| table.number(line, fields, c, name))
            .collect::<Result<Vec<_>, _>>()?;
        let line_error = |problem: String| DemosError::BadTrajectory {
            path: path.to_path_buf(),
            id: id.clone(),
            location: format!("line {line}"),
            problem,
        };
        match out.last_mut() {
            Some(current) if current.id == id => {
                let prev = *current
                    .times
                    .last()
                    .expect("a started trajectory has a sample");
                if time <= prev {
                    return Err(line_error(format!(
                        "time {time} s does not follow {prev} s"
                    )));
                }
                if target != current.target {
                    return Err(line_error(
                        "the target differs from the trajectory's first row".into(),
                    ));
                }
                current.times.push(time);
                current.samples.push(q);
            }
            _ => {
                if out.iter().any(|t| t.id == id) {
                    return Err(line_error(
                        "rows of this id are not consecutive (the id appeared before)".into(),
                    ));
                }
                if time != 0.0 {
                    return Err(line_error(format!("first time is {time} s, expected 0")));
                }
                out.push(RawTrajectory {
                    id,
                    location: format!("line {line}"),
                    target,
                    times: vec![time],
                    samples: vec![q],
                });
            }
        }
    }
    Ok(out)
}

fn validate(
    path: &Path,
    raw: RawTrajectory,
    model: &RobotModel,
) -> Result<ImportedTrajectory, DemosError> {
    let nv = model.nv();
    let n = raw.samples.len();
    if n < MIN_SAMPLES {
        return Err(bad(
            path,
            &raw,
            format!("{n} samples, at least {MIN_SAMPLES} needed"),
        ));
    }
    if raw.target.iter().any(|x| !x.is_finite()) {
        return Err(bad(path, &raw, "the target is not finite".into()));
    }
    if raw.times.iter().any(|t| !t.is_finite())
        || raw.times[0] != 0.0
        || raw.times.windows(2).any(|w| w[1] <= w[0])
    {
        return Err(bad(
            path,
            &raw,
            "times must start at 0 and increase strictly".into(),
        ));
    }
    let (lo, hi) = (model.lower_limits(), model.upper_limits());
    for (k, q) in raw.samples.iter().enumerate() {
        if q.len() != nv {
            return Err(bad(
                path,
                &raw,
                format!(
                    "sample {} has {} values, the robot has {nv} joints",
                    k + 1,
                    q.len()
                ),
            ));
        }
        for (j, &x) in q.iter().enumerate() {
            let name = &model.joint_names()[j];
            if !x.is_finite() {
                return Err(bad(
                    path,
                    &raw,
                    format!("sample {}: joint `{name}` is not finite", k + 1),
                ));
            }
            if !model.within_joint_limits(j, x) {
                return Err(bad(
                    path,
                    &raw,
                    format!(
                        "sample {}: joint `{name}` = {x} rad is outside its limits [{}, {}]",
                        k + 1,
                        lo[j],
                        hi[j]
                    ),
                ));
            }
        }
    }
    let values = DMatrix::from_fn(n, nv, |k, j| raw.samples[k][j]);
    let mut data = model.make_data();
    forward_kinematics(model, &mut data, &raw.samples[n - 1])?;
    let tip: Vector3<f64> = frame_position(model, &data, model.tip_frame());
    let target = Vector3::from(raw.target);
    let miss = (tip - target).norm();
    if miss > TARGET_TOLERANCE {
        return Err(bad(
            path,
            &raw,
            format!(
                "the last sample's fingertip ({:.4}, {:.4}, {:.4}) m is {:.1} mm from the target; \
                 check the joint order and units (rad)",
                tip.x,
                tip.y,
                tip.z,
                miss * 1e3
            ),
        ));
    }
    let duration = raw.times[n - 1];
    let mut samples = resample_to_grid(&raw.times, &values, GRID_SAMPLES);
    super::import::clamp_rows(model, &mut samples);
    Ok(ImportedTrajectory {
        samples,
        id: raw.id,
        target: raw.target,
        condition: [tip.x, tip.y, tip.z],
        duration,
    })
}
