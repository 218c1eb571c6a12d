//! A parsed snapshot file checked whole: its header, its robot against the URDF, its primitives
//! and database against the robot, its evolution record.

use std::sync::Arc;

use nalgebra::DMatrix;
use serde_json::Value;

use super::{EvolutionRecord, RobotSpec, Snapshot, SnapshotError, field, format};
use crate::database::{
    ClusterLayout, Database, DatabaseError, Primitive, PrimitiveError, StructureSpec,
};
use crate::motion::{GRID_SAMPLES, Trajectory};
use crate::robot::RobotModel;
use format::{FORMAT, FORMAT_VERSION, FileData, OLDEST_FORMAT_VERSION};

pub(super) fn check_header(value: &Value) -> Result<(), SnapshotError> {
    let Value::Object(map) = value else {
        return Err(field("(top level)", "expected a JSON object"));
    };
    match map.get("format") {
        Some(Value::String(s)) if s == FORMAT => {}
        Some(other) => {
            return Err(field(
                "format",
                format!("{other} is not {FORMAT:?}: not an evomotion snapshot"),
            ));
        }
        None => return Err(field("format", "missing: not an evomotion snapshot")),
    }
    match map.get("format_version") {
        Some(v)
            if v.as_u64().is_some_and(|v| {
                (u64::from(OLDEST_FORMAT_VERSION)..=u64::from(FORMAT_VERSION)).contains(&v)
            }) =>
        {
            Ok(())
        }
        Some(v) => Err(SnapshotError::UnsupportedVersion {
            found: v.to_string(),
            supported: FORMAT_VERSION,
        }),
        None => Err(field("format_version", "missing")),
    }
}

pub(super) fn from_data(data: FileData) -> Result<Snapshot, SnapshotError> {
    format::check_id(&data.id).map_err(|p| field("id", p))?;
    if let Some(parent) = &data.parent_id {
        format::check_id(parent).map_err(|p| field("parent_id", p))?;
    }
    format::check_rfc3339_utc(&data.created_at).map_err(|p| field("created_at", p))?;
    if data.grid_samples != GRID_SAMPLES {
        return Err(field(
            "grid_samples",
            format!("is {}, this build uses {GRID_SAMPLES}", data.grid_samples),
        ));
    }
    if !format::is_sha256_tag(&data.checksum) {
        return Err(field(
            "checksum",
            "must be \"sha256:\" followed by 64 lowercase hex digits",
        ));
    }

    // the robot: the URDF must give the chain, and the file's copy of its facts must agree
    let robot = data.robot;
    let model = RobotModel::from_urdf_str(&robot.urdf, &robot.base_link, &robot.tip_link)
        .map_err(|source| SnapshotError::Robot { source })?;
    check_robot_spec(&robot, &model)?;
    let nv = model.nv();

    // the primitives: shapes first, so that every later check may index freely
    let mut primitives = Vec::with_capacity(data.primitives.len());
    for (i, p) in data.primitives.into_iter().enumerate() {
        let at = |f: &str| format!("primitives[{i}].{f}");
        let samples = matrix_from_rows(&p.samples, nv, &at("samples"))?;
        let human = match &p.human {
            Some(rows) => Some(matrix_from_rows(rows, nv, &at("human"))?),
            None => None,
        };
        let hand = match &p.hand {
            Some(rows) => Some(matrix_from_rows(rows, nv, &at("hand"))?),
            None => None,
        };
        if !(p.duration.is_finite() && p.duration > 0.0) {
            return Err(field(
                at("duration"),
                format!("must be finite and positive, got {}", p.duration),
            ));
        }
        let trajectory = Trajectory::new(p.duration, samples)
            .map_err(|e| field(format!("primitives[{i}]"), e.to_string()))?;
        let refused = |e: PrimitiveError| field(at(&e.field), e.problem);
        let mut primitive =
            Primitive::new(p.id, p.condition, trajectory, p.origin, p.cost).map_err(refused)?;
        if let Some(human) = human {
            primitive = primitive.with_human(human).map_err(refused)?;
        }
        if let Some(hand) = hand {
            primitive = primitive.with_hand(hand).map_err(refused)?;
        }
        primitives.push(primitive);
    }
    if primitives.is_empty() {
        return Err(field("primitives", "must hold at least one primitive"));
    }

    // the structure, checked against the primitives by the database itself
    let spec: StructureSpec = data
        .structure
        .spec
        .parse()
        .map_err(|e: DatabaseError| field("structure.spec", e.to_string()))?;
    let s = data.structure;
    let layout = match spec {
        StructureSpec::General { .. } => {
            for (name, present) in [
                ("box_min", s.box_min.is_some()),
                ("box_max", s.box_max.is_some()),
                ("cells", s.cells.is_some()),
            ] {
                if present {
                    return Err(field(
                        format!("structure.{name}"),
                        "not allowed for a general structure",
                    ));
                }
            }
            None
        }
        StructureSpec::Clustered { nx, ny, nz, .. } => {
            let missing = |name: &str| {
                field(
                    format!("structure.{name}"),
                    "required for a clustered structure",
                )
            };
            Some(ClusterLayout {
                dims: [nx, ny, nz],
                box_min: s.box_min.ok_or_else(|| missing("box_min"))?,
                box_max: s.box_max.ok_or_else(|| missing("box_max"))?,
                cells: s.cells.ok_or_else(|| missing("cells"))?,
            })
        }
    };
    let database = Database::from_parts(primitives, spec, layout).map_err(database_field)?;
    check_database_against_robot(&database, &robot)?;

    // derived data stored for readers must agree with the primitives
    let rest = database.rest_posture();
    if data.rest_posture.len() != rest.len() {
        return Err(field(
            "rest_posture",
            format!(
                "has {} values, expected {}",
                data.rest_posture.len(),
                rest.len()
            ),
        ));
    }
    for (j, (stored, mean)) in data.rest_posture.iter().zip(&rest).enumerate() {
        if (stored - mean).abs() > 1e-12 * mean.abs().max(1.0) {
            return Err(field(
                format!("rest_posture[{j}]"),
                format!("is {stored}, the primitives' mean start posture is {mean}"),
            ));
        }
    }
    if let Some(evolution) = &data.evolution {
        check_evolution(evolution)?;
    }
    Ok(Snapshot {
        id: data.id,
        created_at: data.created_at,
        parent_id: data.parent_id,
        description: data.description,
        robot,
        model: Arc::new(model),
        database,
        evolution: data.evolution,
        checksum: data.checksum,
    })
}

/// Rows of a JSON matrix into a `GRID_SAMPLES` × `nv` matrix, naming a wrong shape.
fn matrix_from_rows(rows: &[Vec<f64>], nv: usize, at: &str) -> Result<DMatrix<f64>, SnapshotError> {
    if rows.len() != GRID_SAMPLES {
        return Err(field(
            at,
            format!(
                "has {} rows, expected {GRID_SAMPLES} (the time grid)",
                rows.len()
            ),
        ));
    }
    if let Some((k, row)) = rows.iter().enumerate().find(|(_, r)| r.len() != nv) {
        return Err(field(
            format!("{at}[{k}]"),
            format!("has {} values, expected {nv} (one per joint)", row.len()),
        ));
    }
    Ok(DMatrix::from_fn(GRID_SAMPLES, nv, |k, j| rows[k][j]))
}

/// The JSON path of a database refusal.
fn database_field(e: DatabaseError) -> SnapshotError {
    match e {
        DatabaseError::Primitive {
            index,
            field: f,
            problem,
            ..
        } => field(format!("primitives[{index}].{f}"), problem),
        DatabaseError::DuplicateId { id, first, second } => field(
            format!("primitives[{second}].id"),
            format!("{id:?} is also the id of primitives[{first}]"),
        ),
        DatabaseError::JointCount {
            index,
            expected,
            got,
        } => field(
            format!("primitives[{index}].samples"),
            format!("has {got} joints, expected {expected}"),
        ),
        DatabaseError::Layout { problem } => field("structure", problem),
        DatabaseError::Spec { .. } => field("structure.spec", e.to_string()),
        DatabaseError::Empty => field("primitives", e.to_string()),
        DatabaseError::GenerationMismatch { .. } => field("primitives", e.to_string()),
    }
}

fn check_robot_spec(robot: &RobotSpec, model: &RobotModel) -> Result<(), SnapshotError> {
    let mismatch = |f: String, expected: String, found: String| SnapshotError::RobotMismatch {
        field: f,
        expected,
        found,
    };
    if robot.name != model.robot_name() {
        return Err(mismatch(
            "robot.name".into(),
            format!("{:?}", model.robot_name()),
            format!("{:?}", robot.name),
        ));
    }
    let names: Vec<String> = model.joint_names().iter().map(|n| n.to_string()).collect();
    if robot.joint_names != names {
        return Err(mismatch(
            "robot.joint_names".into(),
            format!("{names:?}"),
            format!("{:?}", robot.joint_names),
        ));
    }
    for (name, file, urdf) in [
        ("lower", &robot.lower, model.lower_limits()),
        ("upper", &robot.upper, model.upper_limits()),
        ("velocity", &robot.velocity, model.velocity_limits()),
        ("effort", &robot.effort, model.effort_limits()),
    ] {
        if file.len() != urdf.len() {
            return Err(mismatch(
                format!("robot.{name}"),
                format!("{} values", urdf.len()),
                format!("{} values", file.len()),
            ));
        }
        if let Some(j) = (0..file.len()).find(|&j| file[j] != urdf[j]) {
            return Err(mismatch(
                format!("robot.{name}[{j}]"),
                urdf[j].to_string(),
                file[j].to_string(),
            ));
        }
    }
    Ok(())
}

/// Joint count and position limits of every sample (and kept human sample).
pub(super) fn check_database_against_robot(
    database: &Database,
    robot: &RobotSpec,
) -> Result<(), SnapshotError> {
    let nv = robot.joint_names.len();
    if database.nv() != nv {
        return Err(field(
            "primitives[0].samples",
            format!("has {} joints, the robot has {nv}", database.nv()),
        ));
    }
    for (i, p) in database.primitives().iter().enumerate() {
        let mats = [
            ("samples", Some(p.trajectory().samples())),
            ("human", p.human()),
            ("hand", p.hand()),
        ];
        for (name, m) in mats {
            let Some(m) = m else { continue };
            for k in 0..m.nrows() {
                for j in 0..nv {
                    let v = m[(k, j)];
                    let (lo, hi) = (robot.lower[j], robot.upper[j]);
                    if !(v >= lo - crate::robot::LIMIT_TOLERANCE
                        && v <= hi + crate::robot::LIMIT_TOLERANCE)
                    {
                        return Err(field(
                            format!("primitives[{i}].{name}[{k}][{j}]"),
                            format!(
                                "{v} is outside the limits [{lo}, {hi}] of joint {:?}",
                                robot.joint_names[j]
                            ),
                        ));
                    }
                }
            }
        }
    }
    Ok(())
}

pub(super) fn check_evolution(evolution: &EvolutionRecord) -> Result<(), SnapshotError> {
    for (i, row) in evolution.history.iter().enumerate() {
        for (name, v) in [
            ("total_cost", row.total_cost),
            ("mean_cost", row.mean_cost),
            ("human_drift", row.human_drift),
        ] {
            if !v.is_finite() {
                return Err(field(
                    format!("evolution.history[{i}].{name}"),
                    "must be finite",
                ));
            }
        }
    }
    Ok(())
}
