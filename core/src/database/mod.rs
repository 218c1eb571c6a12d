//! Motion primitives and the database structures (general, clustered) that select them.
//!
//! A [`Database`] is a set of [`Primitive`]s (one per condition) plus a structure
//! ([`StructureSpec`]) that answers "which primitives inform a motion for this condition"
//! ([`Database::select`], [`Database::select_for`]). The selection rules, the clustered layout and
//! the presets are documented in [`structure`]. Restructuring to a clustered structure keeps only the
//! primitives its cells keep: that is how the database gets smaller.
//!
//! A database is immutable and validated at construction: at least one primitive, unique non-empty
//! ids, one joint count, finite conditions, samples of shape `GRID_SAMPLES` × nv, durations > 0.

pub mod primitive;
pub mod structure;

pub use primitive::{Origin, Primitive, PrimitiveError, torque_cost};
pub use structure::{ClusterLayout, DEFAULT_GENERAL_K, StructureSpec};

use std::collections::HashMap;

use structure::distance2;

/// The diagonal of the condition box of the default robot's shipped human database
/// (`db_snapshots/human.json`), m: the reference of [`Database::length_scale`].
pub const DEFAULT_ROBOT_CONDITION_DIAGONAL: f64 = 0.4837352679472245;

/// `ratio` rounded to the nearest power of two (from 2⁻²⁰ to 2²⁰); 1 when it is not a positive
/// number. The robot scales that need a robot's order, not its digits, round with it
/// ([`Database::length_scale`], `generate::optimize::torque_scale`), so that they are exactly 1
/// on every database of the default robot.
#[must_use]
pub fn nearest_power_of_two(ratio: f64) -> f64 {
    if !(ratio.is_finite() && ratio > 0.0) {
        return 1.0;
    }
    2f64.powi(ratio.log2().round().clamp(-20.0, 20.0) as i32)
}

/// Why a database, a structure spec or a cluster layout was refused.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum DatabaseError {
    /// No primitives.
    #[error("a database needs at least one primitive")]
    Empty,
    /// A structure spec string or its parameters are invalid.
    #[error("invalid structure spec {input:?}: {problem}")]
    Spec {
        /// The spec as given.
        input: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A primitive is malformed.
    #[error("primitive {index} ({id:?}) {field}: {problem}")]
    Primitive {
        /// Position in the primitive list.
        index: usize,
        /// Its id.
        id: String,
        /// The offending field, e.g. `duration` or `samples[17][2]`.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// Two primitives share an id.
    #[error("primitives {first} and {second} share the id {id:?}")]
    DuplicateId {
        /// The shared id.
        id: String,
        /// Index of the first.
        first: usize,
        /// Index of the second.
        second: usize,
    },
    /// A primitive's joint count differs from the first primitive's.
    #[error("primitive {index} has {got} joints, the database has {expected}")]
    JointCount {
        /// Position in the primitive list.
        index: usize,
        /// The database's joint count (that of primitive 0).
        expected: usize,
        /// This primitive's.
        got: usize,
    },
    /// A stored cluster layout is inconsistent with the primitives or the spec.
    #[error("cluster layout: {problem}")]
    Layout {
        /// What is inconsistent.
        problem: String,
    },
    /// A new generation does not correspond one-to-one to the database's primitives.
    #[error("new generation, primitive {index}: {problem}")]
    GenerationMismatch {
        /// Position in the primitive list.
        index: usize,
        /// What differs (count, id, condition, joint count).
        problem: String,
    },
}

/// The primitives that inform a motion for one condition.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Selection {
    /// Indices into [`Database::primitives`], nearest condition first (ties by index).
    pub indices: Vec<usize>,
    /// Euclidean distance (m) from the query condition to each selected primitive's condition.
    pub distances: Vec<f64>,
    /// The grid cell that answered (clustered structures), `None` for general.
    pub cell: Option<[usize; 3]>,
}

impl Selection {
    /// Number of selected primitives.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Whether nothing was selected (never the case for a valid database).
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }
}

/// A validated set of primitives behind a selection structure.
#[derive(Debug, Clone)]
pub struct Database {
    primitives: Vec<Primitive>,
    spec: StructureSpec,
    /// Present iff the spec is clustered.
    layout: Option<ClusterLayout>,
    /// Linear cell index of each primitive (clustered), empty otherwise.
    cell_of_primitive: Vec<usize>,
    /// Each primitive's condition, contiguous for the selection loop.
    conditions: Vec<[f64; 3]>,
    /// The axis-aligned box `(min, max)` of the conditions, m.
    condition_box: ([f64; 3], [f64; 3]),
    nv: usize,
    /// The mean torque cost of the primitives' real reaches ([`Database::reach_cost`]), computed
    /// on first use.
    reach_cost: std::sync::OnceLock<f64>,
}

impl Database {
    /// Builds a database with the given structure.
    ///
    /// For `general`, every primitive is kept. For `clustered`, the layout is built over all the
    /// given conditions (see [`structure`]) and only the kept primitives remain, in their original
    /// relative order.
    ///
    /// # Errors
    /// [`DatabaseError`] naming the offending primitive or parameter.
    pub fn new(primitives: Vec<Primitive>, spec: StructureSpec) -> Result<Database, DatabaseError> {
        spec.validate()?;
        check_primitives(&primitives)?;
        match spec {
            StructureSpec::General { .. } => Self::assemble(primitives, spec, None),
            StructureSpec::Clustered {
                nx,
                ny,
                nz,
                per_cell,
            } => {
                let conditions: Vec<[f64; 3]> = primitives.iter().map(|p| p.condition()).collect();
                let layout = ClusterLayout::build(&conditions, [nx, ny, nz], per_cell)?;
                // keep the chosen primitives, in their original order, and renumber the cells
                let mut keep = vec![false; primitives.len()];
                for &i in layout.cells.iter().flatten() {
                    keep[i] = true;
                }
                let mut renumber = vec![usize::MAX; primitives.len()];
                let mut kept = Vec::new();
                for (old, p) in primitives.into_iter().enumerate() {
                    if keep[old] {
                        renumber[old] = kept.len();
                        kept.push(p);
                    }
                }
                let cells = layout
                    .cells
                    .iter()
                    .map(|c| c.iter().map(|&i| renumber[i]).collect())
                    .collect();
                let layout = ClusterLayout { cells, ..layout };
                Self::assemble(kept, spec, Some(layout))
            }
        }
    }

    /// Rebuilds a database from stored parts (a snapshot): the primitives as they are and, for a
    /// clustered spec, the stored layout, which is checked against the primitives rather than
    /// recomputed (the box of a restructured database is that of the primitives it came from).
    ///
    /// # Errors
    /// [`DatabaseError`] for a malformed primitive, a layout given for a general spec or missing for
    /// a clustered one, or a layout inconsistent with the primitives ([`ClusterLayout::check`]).
    pub fn from_parts(
        primitives: Vec<Primitive>,
        spec: StructureSpec,
        layout: Option<ClusterLayout>,
    ) -> Result<Database, DatabaseError> {
        spec.validate()?;
        check_primitives(&primitives)?;
        match (spec, layout) {
            (StructureSpec::General { .. }, None) => Self::assemble(primitives, spec, None),
            (StructureSpec::General { .. }, Some(_)) => Err(DatabaseError::Layout {
                problem: "a general structure has no cells".into(),
            }),
            (StructureSpec::Clustered { .. }, None) => Err(DatabaseError::Layout {
                problem: "a clustered structure needs its box and cells".into(),
            }),
            (
                StructureSpec::Clustered {
                    nx,
                    ny,
                    nz,
                    per_cell,
                },
                Some(layout),
            ) => {
                let conditions: Vec<[f64; 3]> = primitives.iter().map(|p| p.condition()).collect();
                layout.check(&conditions, [nx, ny, nz], per_cell)?;
                Self::assemble(primitives, spec, Some(layout))
            }
        }
    }

    fn assemble(
        primitives: Vec<Primitive>,
        spec: StructureSpec,
        layout: Option<ClusterLayout>,
    ) -> Result<Database, DatabaseError> {
        let conditions: Vec<[f64; 3]> = primitives.iter().map(|p| p.condition()).collect();
        let mut condition_box = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for c in &conditions {
            for (a, &x) in c.iter().enumerate() {
                condition_box.0[a] = condition_box.0[a].min(x);
                condition_box.1[a] = condition_box.1[a].max(x);
            }
        }
        let mut cell_of_primitive = Vec::new();
        if let Some(layout) = &layout {
            cell_of_primitive = vec![0; primitives.len()];
            for (cell, kept) in layout.cells.iter().enumerate() {
                for &i in kept {
                    cell_of_primitive[i] = cell;
                }
            }
        }
        let nv = primitives[0].nv();
        Ok(Database {
            primitives,
            spec,
            layout,
            cell_of_primitive,
            conditions,
            condition_box,
            nv,
            reach_cost: std::sync::OnceLock::new(),
        })
    }

    /// The primitives, in database order (the indices of [`Selection::indices`]).
    pub fn primitives(&self) -> &[Primitive] {
        &self.primitives
    }

    /// The structure.
    pub fn spec(&self) -> &StructureSpec {
        &self.spec
    }

    /// The clustered layout (box and kept cells), `None` for general.
    pub fn layout(&self) -> Option<&ClusterLayout> {
        self.layout.as_ref()
    }

    /// The axis-aligned box `(min, max)` of the primitives' conditions (m, base frame), computed
    /// once when the database is built: the support check of every answer, the report's targets
    /// and the snapshot summary read it.
    pub fn condition_box(&self) -> ([f64; 3], [f64; 3]) {
        self.condition_box
    }

    /// The length scale of the database's robot for the evolution's hand band: the diagonal of
    /// [`Database::condition_box`] (the people's reaching space as placed on the robot) over the
    /// default robot's ([`DEFAULT_ROBOT_CONDITION_DIAGONAL`]), rounded to the nearest power of two
    /// (from 2⁻²⁰ to 2²⁰), as the torque scale is: the band needs the order of the robot's size,
    /// not its digits, and the rounding keeps exactly 1 on the default robot's databases (the
    /// shipped ones; every leave-one-subject-out fold of the human one; the 8 people's). 1 for a
    /// single condition. The public robots' human databases (`demos import --robot
    /// robots/NAME.toml --structure general:9`): Panda 1.65 → 2, UR5 1.97 → 2, iiwa 1.93 → 2,
    /// Talos 1.04 → 1, iCub 0.56 → 0.5 (the placed people's shoulder–wrist length over the default
    /// robot's: 1.73, 1.98, 1.93, 1.07, 0.56). A box of a few conditions does not measure the
    /// robot (a fold of the shipped `clustered_type2` measures 0.5), so a request's band does not
    /// use it: the evolution takes it once, from the database it starts from.
    pub fn length_scale(&self) -> f64 {
        let (lo, hi) = self.condition_box;
        let diagonal = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
        nearest_power_of_two(diagonal / DEFAULT_ROBOT_CONDITION_DIAGONAL)
    }

    /// The mean torque cost `½∫‖τ‖²dt` of the primitives' **real reaches** on `model`, N²·m²·s
    /// ([`Primitive::real_motion`]: each one's human ancestor when it keeps it, else its own
    /// motion), in primitive order. It measures the robot, not how far the database was evolved:
    /// the evolution lowers the stored costs, not these. Computed once per database (one
    /// inverse-dynamics pass per primitive) and kept; the robot's torque scales of the evolution
    /// and of a request are this over the default robot's.
    ///
    /// # Errors
    /// A robot error from the dynamics (nothing is kept then).
    pub fn reach_cost(
        &self,
        model: &crate::robot::RobotModel,
    ) -> Result<f64, crate::robot::RobotError> {
        if let Some(cost) = self.reach_cost.get() {
            return Ok(*cost);
        }
        let mut data = model.make_data();
        let mut total = 0.0;
        for p in &self.primitives {
            total += primitive::torque_cost(model, &mut data, p.real_motion())?;
        }
        let mean = total / self.primitives.len().max(1) as f64;
        Ok(*self.reach_cost.get_or_init(|| mean))
    }

    /// Number of joints of every primitive.
    pub fn nv(&self) -> usize {
        self.nv
    }

    /// Number of primitives.
    pub fn len(&self) -> usize {
        self.primitives.len()
    }

    /// Always false: a database holds at least one primitive.
    pub fn is_empty(&self) -> bool {
        self.primitives.is_empty()
    }

    /// The primitives that inform a motion for a new condition (m, base frame), nearest first.
    ///
    /// General: the `min(k, len)` nearest conditions. Clustered: the kept primitives of the cell
    /// holding the condition (clamped into the box); an empty cell defers to the cell holding the
    /// nearest kept condition. A non-finite condition gives a deterministic but meaningless answer;
    /// callers validate requests.
    pub fn select(&self, condition: &[f64; 3]) -> Selection {
        let mut out = Selection::default();
        self.select_into(condition, &mut out);
        out
    }

    /// [`Database::select`] into a reused [`Selection`]: no allocation once its vectors have grown.
    pub fn select_into(&self, condition: &[f64; 3], out: &mut Selection) {
        out.indices.clear();
        out.distances.clear();
        out.cell = None;
        match (&self.spec, &self.layout) {
            (StructureSpec::Clustered { .. }, Some(layout)) => {
                let mut cell = layout.linear_cell_of(condition);
                if layout.cells[cell].is_empty() {
                    let nearest = self.nearest_index(condition);
                    cell = self.cell_of_primitive[nearest];
                }
                out.indices.extend_from_slice(&layout.cells[cell]);
                out.cell = Some(layout.unlinear(cell));
                self.sort_by_distance(condition, &mut out.indices);
            }
            (StructureSpec::General { k }, _)
            | (StructureSpec::Clustered { per_cell: k, .. }, _) => {
                out.indices.extend(0..self.primitives.len());
                self.keep_nearest(condition, &mut out.indices, *k);
            }
        }
        self.fill_distances(condition, out);
    }

    /// The primitives that inform the genetic operator for parent `index`: always contains `index`.
    ///
    /// General: the parent first, then its `k − 1` nearest others. Clustered: the parent's cell,
    /// nearest first.
    ///
    /// # Panics
    /// If `index` is out of range (a caller bug: indices come from this database).
    pub fn select_for(&self, index: usize) -> Selection {
        assert!(
            index < self.primitives.len(),
            "select_for: primitive index {index} out of range ({} primitives)",
            self.primitives.len()
        );
        let condition = self.conditions[index];
        let mut out = Selection::default();
        match (&self.spec, &self.layout) {
            (StructureSpec::Clustered { .. }, Some(layout)) => {
                let cell = self.cell_of_primitive[index];
                out.indices.extend_from_slice(&layout.cells[cell]);
                out.cell = Some(layout.unlinear(cell));
                self.sort_by_distance(&condition, &mut out.indices);
            }
            (StructureSpec::General { k }, _)
            | (StructureSpec::Clustered { per_cell: k, .. }, _) => {
                out.indices
                    .extend((0..self.primitives.len()).filter(|&i| i != index));
                self.keep_nearest(&condition, &mut out.indices, k.saturating_sub(1));
                out.indices.insert(0, index);
            }
        }
        self.fill_distances(&condition, &mut out);
        out
    }

    /// A database of the same primitives under another structure (clustered keeps only its cells'
    /// picks, so restructuring cannot bring back primitives an earlier clustering dropped).
    ///
    /// # Errors
    /// [`DatabaseError::Spec`] for an invalid spec.
    pub fn restructure(&self, spec: StructureSpec) -> Result<Database, DatabaseError> {
        Database::new(self.primitives.clone(), spec)
    }

    /// Mean start posture `q(0)` of the primitives (rad, length nv): where a motion starts when the
    /// caller gives none.
    pub fn rest_posture(&self) -> Vec<f64> {
        let mut mean = vec![0.0; self.nv];
        for p in &self.primitives {
            for (j, m) in mean.iter_mut().enumerate() {
                *m += p.trajectory().samples()[(0, j)];
            }
        }
        let n = self.primitives.len() as f64;
        mean.iter_mut().for_each(|m| *m /= n);
        mean
    }

    /// The same structure (spec, layout, cells) over a new generation of primitives, which must be
    /// the old ones one-to-one: same count, order, ids, conditions and joint count.
    ///
    /// # Errors
    /// [`DatabaseError::GenerationMismatch`] or a malformed primitive.
    pub fn with_primitives(&self, primitives: Vec<Primitive>) -> Result<Database, DatabaseError> {
        if primitives.len() != self.primitives.len() {
            return Err(DatabaseError::GenerationMismatch {
                index: primitives.len().min(self.primitives.len()),
                problem: format!(
                    "{} primitives given, the database has {}",
                    primitives.len(),
                    self.primitives.len()
                ),
            });
        }
        for (index, (new, old)) in primitives.iter().zip(&self.primitives).enumerate() {
            let problem = if new.id() != old.id() {
                format!("id {:?} where the database has {:?}", new.id(), old.id())
            } else if new.condition() != old.condition() {
                format!(
                    "condition {:?} differs from the database's {:?}",
                    new.condition(),
                    old.condition()
                )
            } else if new.nv() != self.nv {
                format!("{} joints, the database has {}", new.nv(), self.nv)
            } else {
                continue;
            };
            return Err(DatabaseError::GenerationMismatch { index, problem });
        }
        check_primitives(&primitives)?;
        Ok(Database {
            primitives,
            spec: self.spec,
            layout: self.layout.clone(),
            cell_of_primitive: self.cell_of_primitive.clone(),
            conditions: self.conditions.clone(),
            condition_box: self.condition_box,
            nv: self.nv,
            reach_cost: std::sync::OnceLock::new(),
        })
    }

    /// Corners `(min, max)` of every cell in linear order (clustered), m; empty for general.
    pub fn cell_boxes(&self) -> Vec<([f64; 3], [f64; 3])> {
        match &self.layout {
            Some(layout) => (0..layout.cell_count())
                .map(|c| layout.cell_box(c))
                .collect(),
            None => Vec::new(),
        }
    }

    /// Index of the primitive with the given id.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.primitives.iter().position(|p| p.id() == id)
    }

    /// Sum of the primitives' torque costs (the database fitness), N²·m²·s.
    pub fn total_cost(&self) -> f64 {
        self.primitives.iter().map(|p| p.cost()).sum()
    }

    fn nearest_index(&self, condition: &[f64; 3]) -> usize {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (i, c) in self.conditions.iter().enumerate() {
            let d = distance2(c, condition);
            if d < best_d {
                best = i;
                best_d = d;
            }
        }
        best
    }

    fn key(&self, condition: &[f64; 3], i: usize) -> f64 {
        distance2(&self.conditions[i], condition)
    }

    fn sort_by_distance(&self, condition: &[f64; 3], indices: &mut [usize]) {
        indices.sort_unstable_by(|&a, &b| {
            self.key(condition, a)
                .total_cmp(&self.key(condition, b))
                .then(a.cmp(&b))
        });
    }

    /// Keeps the `k` nearest of `indices` (all if fewer), sorted nearest first, ties by index.
    fn keep_nearest(&self, condition: &[f64; 3], indices: &mut Vec<usize>, k: usize) {
        let order = |&a: &usize, &b: &usize| {
            self.key(condition, a)
                .total_cmp(&self.key(condition, b))
                .then(a.cmp(&b))
        };
        if k == 0 {
            indices.clear();
            return;
        }
        if k < indices.len() {
            indices.select_nth_unstable_by(k - 1, order);
            indices.truncate(k);
        }
        indices.sort_unstable_by(order);
    }

    fn fill_distances(&self, condition: &[f64; 3], out: &mut Selection) {
        out.distances.clear();
        out.distances
            .extend(out.indices.iter().map(|&i| self.key(condition, i).sqrt()));
    }
}

fn check_primitives(primitives: &[Primitive]) -> Result<(), DatabaseError> {
    let first = primitives.first().ok_or(DatabaseError::Empty)?;
    let nv = first.nv();
    if nv == 0 {
        return Err(DatabaseError::Primitive {
            index: 0,
            id: first.id().to_string(),
            field: "samples".into(),
            problem: "has no joint columns".into(),
        });
    }
    let mut ids: HashMap<&str, usize> = HashMap::with_capacity(primitives.len());
    for (index, p) in primitives.iter().enumerate() {
        if p.nv() != nv {
            return Err(DatabaseError::JointCount {
                index,
                expected: nv,
                got: p.nv(),
            });
        }
        if let Some(&first) = ids.get(p.id()) {
            return Err(DatabaseError::DuplicateId {
                id: p.id().to_string(),
                first,
                second: index,
            });
        }
        ids.insert(p.id(), index);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

    use super::*;
    use crate::motion::{GRID_SAMPLES, Trajectory};

    /// A smooth 2-joint primitive whose samples encode its index (to check what was kept).
    fn prim(id: &str, condition: [f64; 3], start: f64) -> Primitive {
        let samples = DMatrix::from_fn(GRID_SAMPLES, 2, |k, j| {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            start + 0.1 * (j as f64 + 1.0) * s * s * (3.0 - 2.0 * s)
        });
        Primitive::new(
            id,
            condition,
            Trajectory::new(1.0, samples).unwrap(),
            Origin::Human {
                source: format!("{id}.csv"),
            },
            1.0,
        )
        .unwrap()
    }

    /// `p` with another id, condition or trajectory (the rest kept).
    fn edited(
        p: &Primitive,
        id: &str,
        condition: [f64; 3],
        trajectory: Option<Trajectory>,
    ) -> Primitive {
        let trajectory = trajectory.unwrap_or_else(|| p.trajectory().clone());
        Primitive::new(id, condition, trajectory, p.origin().clone(), p.cost()).unwrap()
    }

    fn line(xs: &[f64]) -> Vec<Primitive> {
        xs.iter()
            .enumerate()
            .map(|(i, &x)| prim(&format!("p{i}"), [x, 0.0, 0.0], i as f64 * 0.01))
            .collect()
    }

    fn ids(db: &Database, sel: &Selection) -> Vec<String> {
        sel.indices
            .iter()
            .map(|&i| db.primitives()[i].id().to_string())
            .collect()
    }

    #[test]
    fn general_selects_the_k_nearest_with_ties_by_index() {
        let db = Database::new(
            line(&[0.0, 1.0, 2.0, 3.0, 4.0]),
            StructureSpec::General { k: 3 },
        )
        .unwrap();
        let sel = db.select(&[2.5, 0.0, 0.0]);
        // distances 2.5, 1.5, 0.5, 0.5, 1.5: the two 0.5 ties in index order, then 1 before 4
        assert_eq!(sel.indices, vec![2, 3, 1]);
        assert_eq!(sel.distances, vec![0.5, 0.5, 1.5]);
        assert_eq!(sel.cell, None);
        let off_axis = db.select(&[4.0, 3.0, 0.0]);
        assert_eq!(off_axis.indices, vec![4, 3, 2]);
        assert!((off_axis.distances[0] - 3.0).abs() < 1e-15);
        assert!((off_axis.distances[1] - 10.0_f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn general_k_larger_than_the_database_selects_everything() {
        let db = Database::new(line(&[0.0, 1.0, 2.0]), StructureSpec::General { k: 10 }).unwrap();
        assert_eq!(db.select(&[5.0, 0.0, 0.0]).indices, vec![2, 1, 0]);
        assert_eq!(db.select_for(0).indices, vec![0, 1, 2]);
    }

    #[test]
    fn select_for_always_contains_the_parent_even_among_duplicates() {
        let db =
            Database::new(line(&[1.0, 1.0, 1.0, 5.0]), StructureSpec::General { k: 2 }).unwrap();
        let sel = db.select_for(2);
        assert_eq!(sel.indices, vec![2, 0]);
        assert_eq!(sel.distances, vec![0.0, 0.0]);
        assert_eq!(db.select_for(3).indices, vec![3, 0]);
    }

    #[test]
    fn select_into_reuses_buffers_and_agrees_with_select() {
        let db =
            Database::new(line(&[0.0, 1.0, 2.0, 3.0]), StructureSpec::General { k: 2 }).unwrap();
        let mut sel = Selection::default();
        db.select_into(&[0.2, 0.0, 0.0], &mut sel);
        let capacity = sel.indices.capacity();
        db.select_into(&[2.9, 0.0, 0.0], &mut sel);
        assert_eq!(sel, db.select(&[2.9, 0.0, 0.0]));
        assert_eq!(sel.indices.capacity(), capacity);
    }

    #[test]
    fn clustered_keeps_only_each_cells_spread_picks() {
        // 2×1×1 over x ∈ [0, 4]: left cell (x < 2) holds p0, p1, p2, right cell holds p3
        let prims = line(&[0.0, 0.9, 1.0, 4.0]);
        let spec = StructureSpec::Clustered {
            nx: 2,
            ny: 1,
            nz: 1,
            per_cell: 2,
        };
        let db = Database::new(prims, spec).unwrap();
        // left centre x = 1: nearest is p2 (x=1.0); farthest from it is p0 → p1 dropped
        let kept: Vec<&str> = db.primitives().iter().map(|p| p.id()).collect();
        assert_eq!(kept, vec!["p0", "p2", "p3"]);
        let layout = db.layout().unwrap();
        assert_eq!(layout.cells, vec![vec![1, 0], vec![2]]);
        // the samples moved with their ids
        assert_eq!(db.primitives()[1].trajectory().samples()[(0, 0)], 0.02);
        let sel = db.select(&[0.2, 0.0, 0.0]);
        assert_eq!(ids(&db, &sel), vec!["p0", "p2"]);
        assert_eq!(sel.cell, Some([0, 0, 0]));
        assert_eq!(db.cell_boxes().len(), 2);
    }

    #[test]
    fn clustered_empty_cell_defers_to_the_cell_of_the_nearest_kept_condition() {
        // 3×1×1 over x ∈ [0, 3]: cells [0,1), [1,2), [2,3]; the middle one is empty
        let prims = line(&[0.0, 0.5, 2.5, 3.0]);
        let spec = StructureSpec::Clustered {
            nx: 3,
            ny: 1,
            nz: 1,
            per_cell: 3,
        };
        let db = Database::new(prims, spec).unwrap();
        assert!(db.layout().unwrap().cells[1].is_empty());
        let left = db.select(&[1.4, 0.0, 0.0]);
        assert_eq!(left.cell, Some([0, 0, 0]));
        assert_eq!(ids(&db, &left), vec!["p1", "p0"]);
        let right = db.select(&[1.6, 0.0, 0.0]);
        assert_eq!(right.cell, Some([2, 0, 0]));
        assert_eq!(ids(&db, &right), vec!["p2", "p3"]);
    }

    #[test]
    fn clustered_conditions_outside_the_box_are_clamped_into_the_nearest_cell() {
        let prims = vec![
            prim("a", [0.0, 0.0, 0.0], 0.0),
            prim("b", [2.0, 0.0, 0.0], 0.0),
            prim("c", [0.0, 2.0, 0.0], 0.0),
            prim("d", [2.0, 2.0, 0.0], 0.0),
        ];
        let spec = StructureSpec::Clustered {
            nx: 2,
            ny: 2,
            nz: 1,
            per_cell: 1,
        };
        let db = Database::new(prims, spec).unwrap();
        let far = db.select(&[10.0, -10.0, 5.0]);
        assert_eq!(far.cell, Some([1, 0, 0]));
        assert_eq!(ids(&db, &far), vec!["b"]);
        let other = db.select(&[-1.0, 3.0, -7.0]);
        assert_eq!(ids(&db, &other), vec!["c"]);
    }

    #[test]
    fn clustered_select_for_is_the_parents_cell() {
        let prims = line(&[0.0, 0.3, 0.6, 3.0, 3.3]);
        let spec = StructureSpec::Clustered {
            nx: 2,
            ny: 1,
            nz: 1,
            per_cell: 3,
        };
        let db = Database::new(prims, spec).unwrap();
        let sel = db.select_for(4);
        assert_eq!(ids(&db, &sel), vec!["p4", "p3"]);
        assert_eq!(sel.cell, Some([1, 0, 0]));
        for i in 0..db.len() {
            assert!(db.select_for(i).indices.contains(&i));
        }
    }

    #[test]
    fn restructure_changes_the_rule_over_the_same_primitives() {
        let db =
            Database::new(line(&[0.0, 0.9, 1.0, 4.0]), StructureSpec::General { k: 6 }).unwrap();
        let clustered = db
            .restructure(StructureSpec::Clustered {
                nx: 2,
                ny: 1,
                nz: 1,
                per_cell: 2,
            })
            .unwrap();
        assert_eq!(clustered.len(), 3);
        let back = clustered
            .restructure(StructureSpec::General { k: 2 })
            .unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back.select(&[4.0, 0.0, 0.0]).len(), 2);
        assert!(back.layout().is_none());
    }

    #[test]
    fn rest_posture_is_the_mean_start_posture() {
        let db = Database::new(line(&[0.0, 1.0, 2.0]), StructureSpec::default()).unwrap();
        let rest = db.rest_posture();
        assert_eq!(rest.len(), 2);
        assert!((rest[0] - 0.01).abs() < 1e-15 && (rest[1] - 0.01).abs() < 1e-15);
    }

    #[test]
    fn with_primitives_keeps_the_structure_and_refuses_a_different_set() {
        let spec = StructureSpec::Clustered {
            nx: 2,
            ny: 1,
            nz: 1,
            per_cell: 2,
        };
        let db = Database::new(line(&[0.0, 0.9, 1.0, 4.0]), spec).unwrap();
        let mut next = db.primitives().to_vec();
        next[0] = Primitive::new(
            next[0].id(),
            next[0].condition(),
            next[0].trajectory().clone(),
            Origin::evolved(1),
            0.5,
        )
        .unwrap();
        let evolved = db.with_primitives(next.clone()).unwrap();
        assert_eq!(evolved.layout(), db.layout());
        assert_eq!(evolved.primitives()[0].cost(), 0.5);
        let mut renamed = next.clone();
        renamed[1] = edited(&next[1], "other", next[1].condition(), None);
        let err = db.with_primitives(renamed).unwrap_err().to_string();
        assert!(
            err.contains("primitive 1") && err.contains("other"),
            "{err}"
        );
        let mut moved = next.clone();
        let [x, _, z] = next[2].condition();
        moved[2] = edited(&next[2], next[2].id(), [x, 0.1, z], None);
        assert!(matches!(
            db.with_primitives(moved),
            Err(DatabaseError::GenerationMismatch { index: 2, .. })
        ));
        assert!(db.with_primitives(next[..2].to_vec()).is_err());
    }

    #[test]
    fn malformed_primitive_sets_are_refused_naming_the_primitive() {
        assert_eq!(
            Database::new(Vec::new(), StructureSpec::default()).unwrap_err(),
            DatabaseError::Empty
        );
        let mut dup = line(&[0.0, 1.0]);
        dup[1] = edited(&dup[1], "p0", dup[1].condition(), None);
        assert!(matches!(
            Database::new(dup, StructureSpec::default()),
            Err(DatabaseError::DuplicateId {
                first: 0,
                second: 1,
                ..
            })
        ));
        let mut joints = line(&[0.0, 1.0]);
        let three = Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 3)).unwrap();
        joints[1] = edited(&joints[1], "p1", joints[1].condition(), Some(three));
        assert!(matches!(
            Database::new(joints, StructureSpec::default()),
            Err(DatabaseError::JointCount {
                index: 1,
                expected: 2,
                got: 3
            })
        ));
        let err = Database::new(line(&[0.0]), StructureSpec::General { k: 0 }).unwrap_err();
        assert!(matches!(err, DatabaseError::Spec { .. }));
    }

    #[test]
    fn from_parts_accepts_a_built_layout_and_refuses_a_tampered_one() {
        let spec = StructureSpec::Clustered {
            nx: 2,
            ny: 1,
            nz: 1,
            per_cell: 2,
        };
        let db = Database::new(line(&[0.0, 0.9, 1.0, 4.0]), spec).unwrap();
        let layout = db.layout().cloned();
        let again = Database::from_parts(db.primitives().to_vec(), spec, layout.clone()).unwrap();
        assert_eq!(again.select(&[3.0, 0.0, 0.0]), db.select(&[3.0, 0.0, 0.0]));
        let mut tampered = layout.clone().unwrap();
        tampered.cells = vec![vec![0, 1, 2], vec![]];
        assert!(matches!(
            Database::from_parts(db.primitives().to_vec(), spec, Some(tampered)),
            Err(DatabaseError::Layout { .. })
        ));
        assert!(Database::from_parts(db.primitives().to_vec(), spec, None).is_err());
        assert!(
            Database::from_parts(db.primitives().to_vec(), StructureSpec::default(), layout)
                .is_err()
        );
    }
}
