//! Database structures: which primitives inform a motion for a condition.
//!
//! Two structures, one interface ([`crate::database::Database::select`]):
//!
//! - **general** `{ k }`: the `k` primitives whose conditions are nearest (Euclidean) to the query,
//!   ties broken by primitive index; `k` larger than the database means every primitive.
//! - **clustered** `{ nx, ny, nz, per_cell }`: the axis-aligned bounding box of all conditions, padded
//!   by `1e-6 · L` on every side (L = the largest extent over the three axes, 1 m when every condition
//!   is the same point) so that the extreme conditions fall strictly inside, is cut into
//!   `nx × ny × nz` equal cells. Cell `[ix, iy, iz]` has linear index `ix + nx·(iy + ny·iz)`.
//!   Each cell keeps at most `per_cell` of the primitives whose conditions fall in it, chosen for
//!   *spread*: first the one nearest the cell centre, then repeatedly the one whose distance to the
//!   nearest already-kept condition is largest (farthest-point sampling), ties by lowest index. Spread
//!   matters because PCA over near-duplicates has no variance to offer, and because the cell's kept
//!   primitives must cover the whole cell the structure answers for.
//!   A query outside the box is clamped into the nearest cell. A query whose cell keeps nothing uses
//!   the non-empty cell holding the kept condition nearest to the query (ties by index).
//!
//! Presets mirroring the paper (Fig. 5): `type1` = `clustered:3x2x1:3` (six cells, three primitives
//! each), `type2` = `clustered:2x1x1:3` (larger cells: two cells, three primitives each, so a third of
//! type 1's primitives).
//!
//! Every routine here is deterministic: the same conditions give the same layout and selections.

use std::fmt;
use std::str::FromStr;

use super::DatabaseError;

/// Default neighbour count of the general structure, chosen by measurement of quality and speed.
///
/// The online model (paper eq. 5) uses three principal components, which needs at least four
/// primitives (rank ≤ k − 1). Leave-one-subject-out on the shipped human reaches
/// (`evomotion quality loso --structure general:K`, K = 3…12, README "Choosing k") gives a mean
/// RMS joint distance to the held-out real reaches of 12.7° at k = 8 and 13.6° at k = 6 (k = 4:
/// 14.9°, k = 12: 13.6°). Paired on the same 35 reaches, k = 6 is 1.0° ± 0.5° farther from the real
/// reach (23 of 35 farther), and on the report's validation grid the same primitives cost more
/// torque (14.7 vs 11.4) and jerk at k = 6: k = 8 is measurably the better motion. It is also 40 %
/// slower: select + PCA + boundary solve takes 27.8 µs at k = 6 and 38.8 µs at k = 8, over the
/// 30 µs real-time budget (`cargo bench --bench selection`, quiet machine); a whole request takes
/// 74.5 vs 84.8 µs p50. The default is k = 6 for the budget; a deployment that can spend 11 µs
/// more per request gets the better motions with `evomotion snapshot restructure --structure
/// general:8` (or `POST /evolve` with that structure).
pub const DEFAULT_GENERAL_K: usize = 6;

/// A database structure and its parameters, as written in a spec string.
///
/// Parsed from `"general:K"`, `"clustered:NXxNYxNZ:PER_CELL"`, `"type1"` (= `clustered:3x2x1:3`) or
/// `"type2"` (= `clustered:2x1x1:3`); displayed back in the canonical long form.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StructureSpec {
    /// Every primitive is kept; a query is answered by the `k` nearest conditions.
    General {
        /// Number of nearest neighbours (≥ 1).
        k: usize,
    },
    /// The conditions' box is cut into `nx × ny × nz` cells, each keeping `per_cell` primitives.
    Clustered {
        /// Cells along the base frame x axis (≥ 1).
        nx: usize,
        /// Cells along y (≥ 1).
        ny: usize,
        /// Cells along z (≥ 1).
        nz: usize,
        /// Primitives kept per cell (≥ 1).
        per_cell: usize,
    },
}

impl StructureSpec {
    /// The paper's clustered type 1: six cells (3×2×1), three primitives each.
    pub const TYPE1: StructureSpec = StructureSpec::Clustered {
        nx: 3,
        ny: 2,
        nz: 1,
        per_cell: 3,
    };
    /// The paper's clustered type 2: larger cells (2×1×1) with fewer primitives in all.
    pub const TYPE2: StructureSpec = StructureSpec::Clustered {
        nx: 2,
        ny: 1,
        nz: 1,
        per_cell: 3,
    };

    /// Checks that every count is at least one and the cell count does not overflow.
    ///
    /// # Errors
    /// [`DatabaseError::Spec`] naming the offending parameter.
    pub fn validate(&self) -> Result<(), DatabaseError> {
        let bad = |problem: &str| {
            Err(DatabaseError::Spec {
                input: self.to_string(),
                problem: problem.to_string(),
            })
        };
        match *self {
            StructureSpec::General { k } => {
                if k == 0 {
                    return bad("k must be at least 1");
                }
            }
            StructureSpec::Clustered {
                nx,
                ny,
                nz,
                per_cell,
            } => {
                if nx == 0 || ny == 0 || nz == 0 {
                    return bad("every grid dimension must be at least 1");
                }
                if per_cell == 0 {
                    return bad("per_cell must be at least 1");
                }
                match nx.checked_mul(ny).and_then(|c| c.checked_mul(nz)) {
                    Some(c) if c <= MAX_CELLS => {}
                    _ => return bad("too many cells (at most 1000000)"),
                }
            }
        }
        Ok(())
    }

    /// Whether this is a clustered structure.
    pub fn is_clustered(&self) -> bool {
        matches!(self, StructureSpec::Clustered { .. })
    }
}

/// Largest accepted cell count (keeps a hostile spec string from allocating without bound).
pub const MAX_CELLS: usize = 1_000_000;

impl Default for StructureSpec {
    fn default() -> Self {
        StructureSpec::General {
            k: DEFAULT_GENERAL_K,
        }
    }
}

impl fmt::Display for StructureSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StructureSpec::General { k } => write!(f, "general:{k}"),
            StructureSpec::Clustered {
                nx,
                ny,
                nz,
                per_cell,
            } => write!(f, "clustered:{nx}x{ny}x{nz}:{per_cell}"),
        }
    }
}

impl FromStr for StructureSpec {
    type Err = DatabaseError;

    fn from_str(input: &str) -> Result<Self, Self::Err> {
        let err = |problem: &str| DatabaseError::Spec {
            input: input.to_string(),
            problem: problem.to_string(),
        };
        let count = |text: &str, what: &str| -> Result<usize, DatabaseError> {
            text.trim()
                .parse::<usize>()
                .map_err(|_| err(&format!("{what} must be a positive integer, got {text:?}")))
        };
        let trimmed = input.trim();
        let spec = match trimmed.to_ascii_lowercase().as_str() {
            "type1" => StructureSpec::TYPE1,
            "type2" => StructureSpec::TYPE2,
            _ => {
                let (kind, rest) = trimmed.split_once(':').ok_or_else(|| {
                    err("expected general:K, clustered:NXxNYxNZ:PER_CELL, type1 or type2")
                })?;
                match kind.trim().to_ascii_lowercase().as_str() {
                    "general" => StructureSpec::General {
                        k: count(rest, "k")?,
                    },
                    "clustered" => {
                        let (grid, per_cell) = rest
                            .split_once(':')
                            .ok_or_else(|| err("clustered needs a grid and a per-cell count, e.g. clustered:3x2x1:3"))?;
                        let dims: Vec<&str> = grid.split(['x', 'X']).collect();
                        if dims.len() != 3 {
                            return Err(err("the grid must be NXxNYxNZ, e.g. 3x2x1"));
                        }
                        StructureSpec::Clustered {
                            nx: count(dims[0], "nx")?,
                            ny: count(dims[1], "ny")?,
                            nz: count(dims[2], "nz")?,
                            per_cell: count(per_cell, "per_cell")?,
                        }
                    }
                    other => {
                        return Err(err(&format!(
                            "unknown structure kind {other:?} (general, clustered, type1, type2)"
                        )));
                    }
                }
            }
        };
        spec.validate().map_err(|e| match e {
            DatabaseError::Spec { problem, .. } => err(&problem),
            other => other,
        })?;
        Ok(spec)
    }
}

/// The cell grid of a clustered structure: the padded box and each cell's kept primitives.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterLayout {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// Lower corner of the (padded) box, m, base frame.
    pub box_min: [f64; 3],
    /// Upper corner of the (padded) box, m, base frame.
    pub box_max: [f64; 3],
    /// Kept primitive indices per cell, in linear cell order `ix + nx·(iy + ny·iz)`, each list in
    /// the order the spread rule chose them.
    pub cells: Vec<Vec<usize>>,
}

impl ClusterLayout {
    /// Builds the layout over `conditions` (indices into that slice): padded bounding box, equal
    /// cells, and each cell's `per_cell` kept primitives by the spread rule of the module docs.
    ///
    /// # Errors
    /// [`DatabaseError::Empty`] for no conditions, [`DatabaseError::Layout`] for a non-finite one.
    pub fn build(
        conditions: &[[f64; 3]],
        dims: [usize; 3],
        per_cell: usize,
    ) -> Result<ClusterLayout, DatabaseError> {
        if conditions.is_empty() {
            return Err(DatabaseError::Empty);
        }
        if let Some(i) = conditions
            .iter()
            .position(|c| c.iter().any(|v| !v.is_finite()))
        {
            return Err(DatabaseError::Layout {
                problem: format!("condition of primitive {i} is not finite"),
            });
        }
        let mut lo = conditions[0];
        let mut hi = conditions[0];
        for c in conditions {
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        let largest = (0..3).map(|a| hi[a] - lo[a]).fold(0.0_f64, f64::max);
        let pad = 1e-6 * if largest > 0.0 { largest } else { 1.0 };
        for a in 0..3 {
            lo[a] -= pad;
            hi[a] += pad;
        }
        let mut layout = ClusterLayout {
            dims,
            box_min: lo,
            box_max: hi,
            cells: vec![Vec::new(); dims[0] * dims[1] * dims[2]],
        };
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); layout.cells.len()];
        for (i, c) in conditions.iter().enumerate() {
            members[layout.linear_cell_of(c)].push(i);
        }
        for (cell, candidates) in members.iter().enumerate() {
            let centre = layout.cell_centre(cell);
            layout.cells[cell] = spread_pick(conditions, candidates, &centre, per_cell);
        }
        Ok(layout)
    }

    /// Number of cells.
    pub fn cell_count(&self) -> usize {
        self.cells.len()
    }

    /// Grid cell `[ix, iy, iz]` holding `point`, clamped into the grid when outside the box.
    ///
    /// A non-finite coordinate lands in cell 0 along that axis (no panic).
    pub fn cell_of(&self, point: &[f64; 3]) -> [usize; 3] {
        let mut out = [0; 3];
        for a in 0..3 {
            let n = self.dims[a];
            let width = (self.box_max[a] - self.box_min[a]) / n as f64;
            let t = ((point[a] - self.box_min[a]) / width).floor();
            // saturating float→int cast: negative and NaN give 0, huge gives usize::MAX
            out[a] = (t.max(0.0) as usize).min(n - 1);
        }
        out
    }

    /// Linear index of the cell holding `point` (clamped), see [`ClusterLayout::cell_of`].
    pub fn linear_cell_of(&self, point: &[f64; 3]) -> usize {
        self.linear(self.cell_of(point))
    }

    /// Linear index `ix + nx·(iy + ny·iz)` of a grid cell.
    pub fn linear(&self, cell: [usize; 3]) -> usize {
        cell[0] + self.dims[0] * (cell[1] + self.dims[1] * cell[2])
    }

    /// Grid cell `[ix, iy, iz]` of a linear index.
    pub fn unlinear(&self, linear: usize) -> [usize; 3] {
        let ix = linear % self.dims[0];
        let rest = linear / self.dims[0];
        [ix, rest % self.dims[1], rest / self.dims[1]]
    }

    /// Corners `(min, max)` of cell `linear`, m, base frame.
    pub fn cell_box(&self, linear: usize) -> ([f64; 3], [f64; 3]) {
        let cell = self.unlinear(linear);
        let mut min = [0.0; 3];
        let mut max = [0.0; 3];
        for a in 0..3 {
            let width = (self.box_max[a] - self.box_min[a]) / self.dims[a] as f64;
            min[a] = self.box_min[a] + width * cell[a] as f64;
            max[a] = if cell[a] + 1 == self.dims[a] {
                self.box_max[a]
            } else {
                self.box_min[a] + width * (cell[a] + 1) as f64
            };
        }
        (min, max)
    }

    /// Centre of cell `linear`, m, base frame.
    pub fn cell_centre(&self, linear: usize) -> [f64; 3] {
        let (min, max) = self.cell_box(linear);
        [
            0.5 * (min[0] + max[0]),
            0.5 * (min[1] + max[1]),
            0.5 * (min[2] + max[2]),
        ]
    }

    /// Checks the layout against the primitives' conditions: the grid matches `spec`, the box is
    /// finite and non-degenerate, every primitive is kept in exactly one cell, that cell is the one
    /// its condition falls in, and no cell keeps more than `per_cell`.
    ///
    /// # Errors
    /// [`DatabaseError::Layout`] naming the first inconsistency.
    pub fn check(
        &self,
        conditions: &[[f64; 3]],
        dims: [usize; 3],
        per_cell: usize,
    ) -> Result<(), DatabaseError> {
        let fail = |problem: String| Err(DatabaseError::Layout { problem });
        if self.dims != dims {
            return fail(format!(
                "grid {:?} does not match the structure's {:?}",
                self.dims, dims
            ));
        }
        for a in 0..3 {
            if !(self.box_min[a].is_finite() && self.box_max[a].is_finite()) {
                return fail("box corners must be finite".to_string());
            }
            if self.box_min[a] >= self.box_max[a] {
                return fail(format!("box min must be below box max on axis {a}"));
            }
        }
        let expected = dims[0] * dims[1] * dims[2];
        if self.cells.len() != expected {
            return fail(format!(
                "{} cells listed, the grid has {expected}",
                self.cells.len()
            ));
        }
        let mut seen = vec![false; conditions.len()];
        for (cell, kept) in self.cells.iter().enumerate() {
            if kept.len() > per_cell {
                return fail(format!(
                    "cell {cell} keeps {} primitives, per_cell is {per_cell}",
                    kept.len()
                ));
            }
            for &i in kept {
                if i >= conditions.len() {
                    return fail(format!(
                        "cell {cell} names primitive {i}, there are {}",
                        conditions.len()
                    ));
                }
                if seen[i] {
                    return fail(format!("primitive {i} is kept twice"));
                }
                seen[i] = true;
                let actual = self.linear_cell_of(&conditions[i]);
                if actual != cell {
                    return fail(format!(
                        "primitive {i} is listed in cell {cell} but its condition lies in cell {actual}"
                    ));
                }
            }
        }
        if let Some(i) = seen.iter().position(|s| !s) {
            return fail(format!("primitive {i} is in no cell"));
        }
        Ok(())
    }
}

/// Farthest-point sampling of up to `count` of `candidates` (ascending indices), starting from the
/// one nearest `centre`; ties by lowest index.
fn spread_pick(
    conditions: &[[f64; 3]],
    candidates: &[usize],
    centre: &[f64; 3],
    count: usize,
) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::with_capacity(count.min(candidates.len()));
    let Some(&first) = candidates.iter().min_by(|&&a, &&b| {
        distance2(&conditions[a], centre)
            .total_cmp(&distance2(&conditions[b], centre))
            .then(a.cmp(&b))
    }) else {
        return kept;
    };
    kept.push(first);
    // nearest[i]: squared distance from candidate i to the nearest kept condition
    let mut nearest: Vec<f64> = candidates
        .iter()
        .map(|&c| distance2(&conditions[c], &conditions[first]))
        .collect();
    while kept.len() < count && kept.len() < candidates.len() {
        let mut best: Option<(usize, f64)> = None;
        for (slot, &c) in candidates.iter().enumerate() {
            if kept.contains(&c) {
                continue;
            }
            if best.is_none_or(|(_, d)| nearest[slot] > d) {
                best = Some((slot, nearest[slot]));
            }
        }
        let Some((slot, _)) = best else { break };
        let chosen = candidates[slot];
        kept.push(chosen);
        for (s, &c) in candidates.iter().enumerate() {
            nearest[s] = nearest[s].min(distance2(&conditions[c], &conditions[chosen]));
        }
    }
    kept
}

/// Squared Euclidean distance.
pub(crate) fn distance2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_strings_parse_and_display_back() {
        for (text, spec) in [
            ("general:6", StructureSpec::General { k: 6 }),
            ("clustered:3x2x1:3", StructureSpec::TYPE1),
            ("type1", StructureSpec::TYPE1),
            ("TYPE2", StructureSpec::TYPE2),
            (
                "clustered:4X1x2:2",
                StructureSpec::Clustered {
                    nx: 4,
                    ny: 1,
                    nz: 2,
                    per_cell: 2,
                },
            ),
        ] {
            let parsed: StructureSpec = text.parse().expect(text);
            assert_eq!(parsed, spec, "{text}");
            assert_eq!(parsed.to_string().parse::<StructureSpec>().unwrap(), spec);
        }
        assert_eq!(StructureSpec::TYPE2.to_string(), "clustered:2x1x1:3");
    }

    #[test]
    fn bad_spec_strings_are_refused_with_the_reason() {
        for (text, needle) in [
            ("general:0", "k must be at least 1"),
            ("general:-1", "k must be a positive integer"),
            ("general", "expected general:K"),
            ("clustered:3x2:3", "NXxNYxNZ"),
            ("clustered:3x2x0:3", "grid dimension"),
            ("clustered:3x2x1:0", "per_cell must be at least 1"),
            ("clustered:3x2x1", "per-cell count"),
            ("clustered:1000x1000x1000:1", "too many cells"),
            ("kmeans:3", "unknown structure kind"),
        ] {
            let err = text.parse::<StructureSpec>().unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
            assert!(err.contains(text), "{text}: {err}");
        }
    }

    #[test]
    fn padded_box_puts_extreme_conditions_in_the_edge_cells() {
        let conditions = [[0.0, 0.0, 0.0], [3.0, 2.0, 0.0], [1.5, 1.0, 0.0]];
        let layout = ClusterLayout::build(&conditions, [3, 2, 1], 3).unwrap();
        assert_eq!(layout.cell_of(&conditions[0]), [0, 0, 0]);
        assert_eq!(layout.cell_of(&conditions[1]), [2, 1, 0]);
        assert_eq!(layout.cell_of(&conditions[2]), [1, 1, 0]);
        assert!(layout.box_min[0] < 0.0 && layout.box_max[0] > 3.0);
        // a degenerate z axis still has positive width
        assert!(layout.box_max[2] - layout.box_min[2] > 0.0);
    }

    #[test]
    fn outside_points_are_clamped_into_the_nearest_cell() {
        let conditions = [[0.0, 0.0, 0.0], [2.0, 2.0, 2.0]];
        let layout = ClusterLayout::build(&conditions, [2, 2, 2], 1).unwrap();
        assert_eq!(layout.cell_of(&[-5.0, 1.5, 9.0]), [0, 1, 1]);
        assert_eq!(layout.cell_of(&[f64::NAN, 1e300, -1e300]), [0, 1, 0]);
    }

    #[test]
    fn linear_and_grid_cell_indices_are_inverse() {
        let layout = ClusterLayout::build(&[[0.0; 3], [1.0; 3]], [3, 2, 4], 1).unwrap();
        for l in 0..layout.cell_count() {
            assert_eq!(layout.linear(layout.unlinear(l)), l);
        }
        assert_eq!(layout.linear([2, 1, 3]), 2 + 3 * (1 + 2 * 3));
    }

    #[test]
    fn spread_rule_starts_near_the_centre_and_then_takes_the_farthest() {
        // one cell over [0,4]×[0,4]×{0}: centre ≈ (2,2,0)
        let conditions = [
            [0.0, 0.0, 0.0], // 0: a corner
            [2.1, 2.0, 0.0], // 1: nearest the centre
            [4.0, 4.0, 0.0], // 2: the opposite corner
            [2.2, 2.0, 0.0], // 3: near 1
            [0.0, 4.0, 0.0], // 4: another corner
        ];
        let layout = ClusterLayout::build(&conditions, [1, 1, 1], 3).unwrap();
        // from 1: corners 0 (d²=8.41), 2 (d²=7.61), 4 (d²=8.41) → 0 (tie with 4, lower index);
        // then min distances: 2 → min(7.61, 32) = 7.61, 4 → min(8.41, 16) = 8.41 → 4
        assert_eq!(layout.cells[0], vec![1, 0, 4]);
    }

    #[test]
    fn spread_rule_ties_go_to_the_lowest_index() {
        let conditions = [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
        ];
        let layout = ClusterLayout::build(&conditions, [1, 1, 1], 2).unwrap();
        // all four equidistant from the centre → 0 first; farthest from 0 is 1
        assert_eq!(layout.cells[0], vec![0, 1]);
    }

    #[test]
    fn check_accepts_the_built_layout_and_names_each_inconsistency() {
        let conditions = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.9, 0.1, 0.0]];
        let layout = ClusterLayout::build(&conditions, [2, 1, 1], 2).unwrap();
        layout.check(&conditions, [2, 1, 1], 2).unwrap();
        let mut moved = layout.clone();
        moved.cells.swap(0, 1);
        let err = moved
            .check(&conditions, [2, 1, 1], 2)
            .unwrap_err()
            .to_string();
        assert!(err.contains("lies in cell"), "{err}");
        let mut twice = layout.clone();
        twice.cells[0].push(0);
        let err = twice
            .check(&conditions, [2, 1, 1], 3)
            .unwrap_err()
            .to_string();
        assert!(err.contains("kept twice"), "{err}");
        let err = layout
            .check(&conditions, [2, 1, 1], 1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("per_cell is 1"), "{err}");
        let err = layout
            .check(&conditions, [1, 2, 1], 2)
            .unwrap_err()
            .to_string();
        assert!(err.contains("grid"), "{err}");
        let mut flat = layout.clone();
        flat.box_max[1] = flat.box_min[1];
        let err = flat
            .check(&conditions, [2, 1, 1], 2)
            .unwrap_err()
            .to_string();
        assert!(err.contains("axis 1"), "{err}");
    }
}
