//! Versioned, self-contained, checksummed database snapshot files.
//!
//! A [`Snapshot`] is a [`Database`] with everything needed to serve it safely: the robot it was
//! made for (URDF text, chain, joint names and limits, checked against each other), where it came
//! from (parent id, evolution parameters and history) and a content checksum. The file layout and
//! the checksum rule are in [`format`](mod@format).
//!
//! Loading ([`Snapshot::from_json_bytes`], [`Snapshot::load`]) verifies everything and never
//! panics: JSON syntax, format name and version, unknown fields, ids and timestamps, the robot (URDF
//! parses, the chain base → tip exists, joint names and limits in the file equal the URDF's), shapes
//! (`GRID_SAMPLES` × nv), finiteness, samples within the joint limits (tolerance
//! [`crate::robot::LIMIT_TOLERANCE`]), durations > 0, unique ids, the structure against the primitives, the stored
//! rest posture, and finally the checksum. Each refusal names the field by its JSON path, e.g.
//! `primitives[3].samples[17][2]`. Saving ([`Snapshot::save_atomic`], [`write_atomic`]) writes a
//! temporary file in the target's directory, fsyncs it, renames it over the target and fsyncs the
//! directory: a crash leaves the old file or the new one, never half of either.

mod files;
pub mod format;
mod parse;
pub mod store;
mod verify;

use std::fs::{self};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::database::{Database, Origin};
use crate::motion::GRID_SAMPLES;
use crate::robot::{RobotModel, UrdfError};
use format::{
    FORMAT, FORMAT_VERSION, FileData, FileView, OLDEST_FORMAT_VERSION, PrimitiveView, Rows,
    StructureView,
};

pub use files::{StaleTemp, is_temp_file_name, remove_temp_files, temp_path, write_atomic};
use parse::parse_value;
pub use parse::{PARSE_BYTES_PER_VALUE, ParseMemory};
use verify::{check_database_against_robot, check_evolution, check_header, from_data};
/// One generation of an evolution run, as kept in the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerationRow {
    /// Generation number (0 = the human database).
    pub generation: u32,
    /// Database fitness Σ J_i, N²·m²·s.
    pub total_cost: f64,
    /// Mean J over the primitives, N²·m²·s.
    pub mean_cost: f64,
    /// Offspring that replaced their parents in this generation.
    pub survivors: usize,
    /// RMS joint distance from the human originals, rad.
    pub human_drift: f64,
    /// Mean chord-removed RMS fingertip distance from the human originals, mm (format version 2;
    /// absent in version-1 files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_path_deviation_mm: Option<f64>,
}

/// How a database was evolved: the run's parameters and its per-generation history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvolutionRecord {
    /// Parameters of the run (generations, structure, seed, tolerance, …), as the evolution wrote them.
    pub params: Value,
    /// One row per generation, in order.
    pub history: Vec<GenerationRow>,
}

/// The robot a snapshot is for, as stored in the file (limits as the URDF gives them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// The URDF's robot name.
    pub name: String,
    /// The full URDF text.
    pub urdf: String,
    /// First link of the chain.
    pub base_link: String,
    /// Last link of the chain (the reach point).
    pub tip_link: String,
    /// Chain joints, base to tip.
    pub joint_names: Vec<String>,
    /// Lower position limits, rad (or m); −∞ is stored as `null`.
    #[serde(
        serialize_with = "format::bounds::serialize",
        deserialize_with = "format::bounds::lower"
    )]
    pub lower: Vec<f64>,
    /// Upper position limits; +∞ is stored as `null`.
    #[serde(
        serialize_with = "format::bounds::serialize",
        deserialize_with = "format::bounds::upper"
    )]
    pub upper: Vec<f64>,
    /// Velocity limits, rad/s; +∞ is stored as `null`.
    #[serde(
        serialize_with = "format::bounds::serialize",
        deserialize_with = "format::bounds::upper"
    )]
    pub velocity: Vec<f64>,
    /// Effort limits, N·m; +∞ is stored as `null`.
    #[serde(
        serialize_with = "format::bounds::serialize",
        deserialize_with = "format::bounds::upper"
    )]
    pub effort: Vec<f64>,
}

impl RobotSpec {
    /// The spec of a model built from `urdf`.
    pub fn from_model(model: &RobotModel, urdf: String) -> RobotSpec {
        RobotSpec {
            name: model.robot_name().to_string(),
            urdf,
            base_link: model.base_link().to_string(),
            tip_link: model.tip_link().to_string(),
            joint_names: model.joint_names().iter().map(|n| n.to_string()).collect(),
            lower: model.lower_limits().to_vec(),
            upper: model.upper_limits().to_vec(),
            velocity: model.velocity_limits().to_vec(),
            effort: model.effort_limits().to_vec(),
        }
    }
}

/// A database with its robot, provenance and checksum; what the service serves.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// Identifier (a safe file name, see [`format::check_id`]).
    id: String,
    /// Creation time, RFC 3339 UTC.
    created_at: String,
    /// The snapshot this one was made from (evolved or restructured), if any.
    parent_id: Option<String>,
    /// Free text for people.
    description: String,
    /// The robot as stored.
    robot: RobotSpec,
    /// The robot model built from `robot.urdf` (not serialised).
    model: Arc<RobotModel>,
    /// The primitives and their structure.
    database: Database,
    /// How the database was evolved, if it was.
    evolution: Option<EvolutionRecord>,
    /// `"sha256:<hex>"` of the canonical bytes (see [`format`](mod@format)).
    checksum: String,
}

/// Why a snapshot was refused (or could not be read or written).
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// Reading or writing a file failed.
    #[error("{action} {path}", path = path.display())]
    Io {
        /// What was being done ("reading", "writing", "renaming onto" …).
        action: &'static str,
        /// The file or directory involved.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Not valid JSON (syntax, truncation, a number out of range such as `1e999`, `NaN`).
    #[error("not valid JSON at line {line} column {column} (in {field}): {message}")]
    Parse {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// JSON path of the value being read when it failed.
        field: String,
        /// The parser's message.
        message: String,
    },
    /// The file's `format_version` is not one this build reads.
    #[error("format_version {found} is not supported (this build reads versions 1 to {supported})")]
    UnsupportedVersion {
        /// The version in the file, as written.
        found: String,
        /// The version this build reads.
        supported: u32,
    },
    /// A field is missing, of the wrong type or shape, or has an invalid value.
    #[error("{field}: {problem}")]
    Field {
        /// JSON path of the field, e.g. `primitives[3].samples[17][2]`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The content does not hash to the stored checksum (the file was altered or damaged).
    #[error("checksum: the file says {stored} but its content hashes to {computed}")]
    Checksum {
        /// The checksum in the file.
        stored: String,
        /// The checksum of the content.
        computed: String,
    },
    /// The stored URDF does not give a robot chain.
    #[error("robot.urdf")]
    Robot {
        /// Why the robot could not be built.
        #[source]
        source: UrdfError,
    },
    /// The file's robot description disagrees with its own URDF.
    #[error("{field} is {found} in the file but {expected} in the robot's URDF")]
    RobotMismatch {
        /// JSON path, e.g. `robot.lower[3]`.
        field: String,
        /// What the URDF gives.
        expected: String,
        /// What the file says.
        found: String,
    },
}

fn field(field: impl Into<String>, problem: impl Into<String>) -> SnapshotError {
    SnapshotError::Field {
        field: field.into(),
        problem: problem.into(),
    }
}

/// The JSON path text of a serde_path_to_error path (`.` for the top level).
fn path_text(path: &serde_path_to_error::Path) -> String {
    let text = path.to_string();
    if text == "." {
        "(top level)".into()
    } else {
        text
    }
}

impl Snapshot {
    /// Identifier (a safe file name, see [`format::check_id`]).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Creation time, RFC 3339 UTC.
    pub fn created_at(&self) -> &str {
        &self.created_at
    }

    /// The snapshot this one was made from (evolved or restructured), if any.
    pub fn parent_id(&self) -> Option<&str> {
        self.parent_id.as_deref()
    }

    /// Free text for people.
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The robot as stored.
    pub fn robot(&self) -> &RobotSpec {
        &self.robot
    }

    /// The robot model built from `robot.urdf`, checked against [`Snapshot::robot`].
    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }

    /// The primitives and their structure.
    pub fn database(&self) -> &Database {
        &self.database
    }

    /// How the database was evolved, if it was.
    pub fn evolution(&self) -> Option<&EvolutionRecord> {
        self.evolution.as_ref()
    }

    /// `"sha256:<hex>"` of the canonical bytes (see [`format`](mod@format)).
    pub fn checksum(&self) -> &str {
        &self.checksum
    }

    /// Builds a snapshot from parts: builds the robot from `urdf` (chain `base_link` → `tip_link`),
    /// checks the database against it (joint count, samples within limits), stamps `created_at` now
    /// and computes the checksum. `id` is the given one or, if `None`, derived from the content
    /// (`snap-` + 16 hex digits of its hash).
    ///
    /// # Errors
    /// [`SnapshotError::Robot`] for a URDF without that chain, [`SnapshotError::Field`] for a bad id
    /// or a database that does not fit the robot (naming the sample).
    #[expect(
        clippy::too_many_arguments,
        reason = "the parts of a snapshot, named as in the file"
    )]
    pub fn build(
        id: Option<String>,
        parent_id: Option<String>,
        description: String,
        urdf: String,
        base_link: &str,
        tip_link: &str,
        database: Database,
        evolution: Option<EvolutionRecord>,
    ) -> Result<Snapshot, SnapshotError> {
        let model = RobotModel::from_urdf_str(&urdf, base_link, tip_link)
            .map_err(|source| SnapshotError::Robot { source })?;
        let robot = RobotSpec::from_model(&model, urdf);
        Self::assemble(
            id,
            parent_id,
            description,
            robot,
            Arc::new(model),
            database,
            evolution,
            format::now_rfc3339(),
        )
    }

    /// A new snapshot of `database` for this snapshot's robot, with this one as parent (for evolved
    /// or restructured databases).
    ///
    /// # Errors
    /// As [`Snapshot::build`].
    pub fn derive(
        &self,
        id: Option<String>,
        description: String,
        database: Database,
        evolution: Option<EvolutionRecord>,
    ) -> Result<Snapshot, SnapshotError> {
        Self::assemble(
            id,
            Some(self.id.clone()),
            description,
            self.robot.clone(),
            Arc::clone(&self.model),
            database,
            evolution,
            format::now_rfc3339(),
        )
    }

    /// The same snapshot stamped with another creation time (RFC 3339 UTC), re-checksummed; for
    /// reproducible files such as the shipped default.
    ///
    /// # Errors
    /// [`SnapshotError::Field`] for a malformed time.
    pub fn with_created_at(mut self, created_at: &str) -> Result<Snapshot, SnapshotError> {
        format::check_rfc3339_utc(created_at).map_err(|p| field("created_at", p))?;
        self.created_at = created_at.to_string();
        self.checksum = format::checksum_of(&self.to_value(""));
        Ok(self)
    }

    #[expect(
        clippy::too_many_arguments,
        reason = "private assembly of the named parts"
    )]
    fn assemble(
        id: Option<String>,
        parent_id: Option<String>,
        description: String,
        robot: RobotSpec,
        model: Arc<RobotModel>,
        database: Database,
        evolution: Option<EvolutionRecord>,
        created_at: String,
    ) -> Result<Snapshot, SnapshotError> {
        if let Some(id) = &id {
            format::check_id(id).map_err(|p| field("id", p))?;
        }
        if let Some(parent) = &parent_id {
            format::check_id(parent).map_err(|p| field("parent_id", p))?;
        }
        check_database_against_robot(&database, &robot)?;
        if let Some(evolution) = &evolution {
            check_evolution(evolution)?;
        }
        let mut snapshot = Snapshot {
            id: id.clone().unwrap_or_default(),
            created_at,
            parent_id,
            description,
            robot,
            model,
            database,
            evolution,
            checksum: String::new(),
        };
        if id.is_none() {
            let content = format::checksum_of(&snapshot.to_value(""));
            snapshot.id = format!("snap-{}", &content["sha256:".len().."sha256:".len() + 16]);
        }
        snapshot.checksum = format::checksum_of(&snapshot.to_value(""));
        Ok(snapshot)
    }

    /// The format version this snapshot is written in: 2 when its evolution history carries
    /// `mean_path_deviation_mm`, else 1 ([`FORMAT_VERSION`]).
    pub fn format_version(&self) -> u32 {
        let v2 = self.evolution.as_ref().is_some_and(|e| {
            e.history
                .iter()
                .any(|row| row.mean_path_deviation_mm.is_some())
        });
        if v2 {
            FORMAT_VERSION
        } else {
            OLDEST_FORMAT_VERSION
        }
    }

    /// The file object as a JSON value, with `checksum` as given.
    fn to_value(&self, checksum: &str) -> Value {
        let rest = self.database.rest_posture();
        let layout = self.database.layout();
        let view = FileView {
            format: FORMAT,
            format_version: self.format_version(),
            id: &self.id,
            created_at: &self.created_at,
            parent_id: self.parent_id.as_deref(),
            description: &self.description,
            robot: &self.robot,
            structure: StructureView {
                spec: self.database.spec().to_string(),
                box_min: layout.map(|l| l.box_min),
                box_max: layout.map(|l| l.box_max),
                cells: layout.map(|l| l.cells.as_slice()),
            },
            rest_posture: &rest,
            grid_samples: GRID_SAMPLES,
            primitives: self
                .database
                .primitives()
                .iter()
                .map(|p| PrimitiveView {
                    id: p.id(),
                    condition: p.condition(),
                    duration: p.trajectory().duration(),
                    origin: p.origin(),
                    cost: p.cost(),
                    samples: Rows(p.trajectory().samples()),
                    human: p.human().map(Rows),
                    hand: p.hand().map(Rows),
                })
                .collect(),
            evolution: self.evolution.as_ref(),
            checksum,
        };
        // every field is a string, a finite number (checked at construction), a bool or a sequence
        serde_json::to_value(&view).expect("snapshot content serialises to JSON")
    }

    /// The file's bytes: the JSON object laid out for reading (see [`format`](mod@format)).
    pub fn to_json_bytes(&self) -> Vec<u8> {
        let value = self.to_value(&self.checksum);
        let mut out = Vec::with_capacity(1 << 20);
        format::write_readable(&mut out, &value, 0);
        out.push(b'\n');
        out
    }

    /// Size of the file this snapshot is written as, bytes.
    pub fn size_bytes(&self) -> usize {
        self.to_json_bytes().len()
    }

    /// Reads and verifies a snapshot file.
    ///
    /// # Errors
    /// [`SnapshotError::Io`] if it cannot be read, otherwise as [`Snapshot::from_json_bytes`].
    pub fn load(path: &Path) -> Result<Snapshot, SnapshotError> {
        // the file's bytes are dropped once parsed, before the checksum and the typed pass
        let value = {
            let bytes = fs::read(path).map_err(|source| SnapshotError::Io {
                action: "reading",
                path: path.to_path_buf(),
                source,
            })?;
            parse_value(&bytes)?
        };
        Self::from_value(value)
    }

    /// Parses and verifies a snapshot (see the module docs for every check). Never panics.
    ///
    /// # Errors
    /// The first problem found, naming the field.
    pub fn from_json_bytes(bytes: &[u8]) -> Result<Snapshot, SnapshotError> {
        Self::from_value(parse_value(bytes)?)
    }

    /// Verifies a parsed file (everything after the syntax).
    fn from_value(value: Value) -> Result<Snapshot, SnapshotError> {
        check_header(&value)?;
        let computed = format::checksum_of(&value);
        let data: FileData =
            serde_path_to_error::deserialize(value).map_err(|e| SnapshotError::Field {
                field: path_text(e.path()),
                problem: e.inner().to_string(),
            })?;
        let snapshot = from_data(data)?;
        if snapshot.checksum != computed {
            return Err(SnapshotError::Checksum {
                stored: snapshot.checksum,
                computed,
            });
        }
        Ok(snapshot)
    }

    /// Writes the snapshot to `path` atomically (see [`write_atomic`]).
    ///
    /// # Errors
    /// [`SnapshotError::Io`]; the previous file at `path`, if any, is then untouched.
    pub fn save_atomic(&self, path: &Path) -> Result<(), SnapshotError> {
        write_atomic(path, &self.to_json_bytes())
    }

    /// Verifies `bytes` as a snapshot and only then writes them, unchanged, atomically to `path`
    /// (an upload or install); a refused file never replaces what is at `path`.
    ///
    /// # Errors
    /// The verification error, or [`SnapshotError::Io`].
    pub fn install(bytes: &[u8], path: &Path) -> Result<Snapshot, SnapshotError> {
        let snapshot = Self::from_json_bytes(bytes)?;
        write_atomic(path, bytes)?;
        Ok(snapshot)
    }

    /// What `evomotion snapshot inspect` prints: robot, structure (with cells), primitives, sizes and
    /// evolution history.
    pub fn summary(&self) -> Value {
        let db = &self.database;
        let prims = db.primitives();
        let human = prims
            .iter()
            .filter(|p| matches!(p.origin(), Origin::Human { .. }))
            .count();
        let last_generation = prims
            .iter()
            .filter_map(|p| match p.origin() {
                Origin::Evolved { generation, .. } => Some(generation),
                Origin::Human { .. } => None,
            })
            .max();
        let durations = prims.iter().map(|p| p.trajectory().duration());
        let (dmin, dmax) = durations.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| {
            (a.min(d), b.max(d))
        });
        let (cmin, cmax) = db.condition_box();
        let cells: Vec<Value> = match db.layout() {
            Some(layout) => (0..layout.cell_count())
                .map(|c| {
                    let (min, max) = layout.cell_box(c);
                    json!({
                        "cell": layout.unlinear(c),
                        "min": min,
                        "max": max,
                        "primitives": layout.cells[c].iter().map(|&i| prims[i].id()).collect::<Vec<_>>(),
                    })
                })
                .collect(),
            None => Vec::new(),
        };
        let total = db.total_cost();
        let bytes = self.size_bytes();
        json!({
            "id": self.id,
            "created_at": self.created_at,
            "parent_id": self.parent_id,
            "description": self.description,
            "checksum": self.checksum,
            "format_version": self.format_version(),
            "robot": {
                "name": self.robot.name,
                "base_link": self.robot.base_link,
                "tip_link": self.robot.tip_link,
                "joints": self.robot.joint_names.len(),
                "joint_names": self.robot.joint_names,
            },
            "structure": {
                "spec": db.spec().to_string(),
                "box_min": db.layout().map(|l| l.box_min),
                "box_max": db.layout().map(|l| l.box_max),
                "cells": cells,
            },
            "primitives": {
                "count": prims.len(),
                "human": human,
                "evolved": prims.len() - human,
                "last_generation": last_generation,
                "with_human_samples": prims.iter().filter(|p| p.human().is_some()).count(),
                "following_their_ancestors_hand": prims.iter().filter(|p| p.follows_ancestor_hand()).count(),
                "with_hand_samples": prims.iter().filter(|p| p.hand().is_some()).count(),
                "total_cost": total,
                "mean_cost": total / prims.len() as f64,
                "duration_min": dmin,
                "duration_max": dmax,
                "conditions_min": cmin,
                "conditions_max": cmax,
                "ids": prims.iter().map(|p| p.id()).collect::<Vec<_>>(),
            },
            "sizes": {
                "bytes": bytes,
                "primitives": prims.len(),
                "samples_per_primitive": GRID_SAMPLES,
                "joint_values": prims.len() * GRID_SAMPLES * db.nv(),
            },
            "rest_posture": db.rest_posture(),
            "evolution_params": self.evolution.as_ref().map(|e| &e.params),
            "history": self.evolution.as_ref().map(|e| e.history.as_slice()).unwrap_or(&[]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_memory_counts_values_outside_strings_across_chunks() {
        let text = br#"{"a": [1, 2, 3], "s": "x, [y] {z}: \" ,"}"#;
        let mut whole = ParseMemory::default();
        whole.feed(text);
        // { : [ , , , : -> 7 separators, plus the first value
        assert_eq!(whole.values, 7);
        assert_eq!(
            whole.estimate(),
            text.len() as u64 + PARSE_BYTES_PER_VALUE * 8
        );
        let mut split = ParseMemory::default();
        for chunk in text.chunks(3) {
            split.feed(chunk);
        }
        assert_eq!(
            split.estimate(),
            whole.estimate(),
            "chunking changes nothing"
        );
        let mut dense = ParseMemory::default();
        dense.feed(b"[0,0,0,0,0,0,0,0,0,0]");
        assert!(dense.estimate() > 16 * 21, "{}", dense.estimate());
    }

    #[test]
    fn a_repeated_key_is_refused_naming_it_and_where() {
        let e = parse_value(br#"{"a": {"b": 1, "b": 2}}"#).unwrap_err();
        let SnapshotError::Field { field, problem } = &e else {
            panic!("{e}");
        };
        assert_eq!(field, "a", "{e}");
        assert!(problem.contains("`b` appears twice"), "{e}");
        assert!(parse_value(br#"{"a": {"b": 1}, "b": [1, 1]}"#).is_ok());
    }
}
