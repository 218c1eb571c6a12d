//! Reading the shipped human-reaching data (UE_ADLdatabase subset, `data/human-reaching/ue-adl-database/`).
//!
//! Two kinds of files, both plain comma-separated text with a header line:
//! - `trials_index.csv`: one row per trial (subject, task, arm, repetition, frame count, duration, the
//!   target, the subject's modelled segment lengths, ...);
//! - `trials/<subject>_<task>_<arm>_<trial>.csv`: one reach at 100 Hz, fingertip, wrist, elbow and
//!   shoulder positions in the per-trial body frame (x right, y forward, z up; origin at the midpoint of
//!   the two shoulder centres at movement onset).
//!
//! Columns are found by header name, so extra or reordered columns are fine; a missing column, a row
//! with the wrong number of fields, a number that does not parse or is not finite, an unknown task or
//! arm, a time that does not increase, or a trial of fewer than [`MIN_FRAMES`] frames is a
//! [`DemosError`] that names the file and the (1-based) line. Positions are converted from the files'
//! millimetres to metres on reading; nothing downstream sees millimetres except the residual reports.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::Vector3;

use super::DemosError;

/// Fewest frames a trial may have (0.09 s at 100 Hz); the shortest real reach has 42.
pub const MIN_FRAMES: usize = 10;

/// The file name of the trial index inside a data directory.
pub const INDEX_FILE: &str = "trials_index.csv";

/// The folder of per-trial files inside a data directory.
pub const TRIALS_DIR: &str = "trials";

/// What the subject did in a trial (upstream task codes F, A and the reach phase of D).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Touch a sticker at the maximal forward reach (`forward`).
    Forward,
    /// Touch a sticker in front of the contralateral foot, elbow extended (`across`).
    Across,
    /// Reach to grasp a cup placed in front of the hand (`drink_reach`).
    DrinkReach,
}

impl Task {
    /// The name used in the data files.
    pub fn as_str(self) -> &'static str {
        match self {
            Task::Forward => "forward",
            Task::Across => "across",
            Task::DrinkReach => "drink_reach",
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Task {
    type Err = ();
    fn from_str(s: &str) -> Result<Self, ()> {
        match s {
            "forward" => Ok(Task::Forward),
            "across" => Ok(Task::Across),
            "drink_reach" => Ok(Task::DrinkReach),
            _ => Err(()),
        }
    }
}

/// Which arm reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Arm {
    /// Right arm (`R`), the one the default robot has.
    #[serde(rename = "R")]
    Right,
    /// Left arm (`L`).
    #[serde(rename = "L")]
    Left,
}

impl FromStr for Arm {
    type Err = ();
    fn from_str(s: &str) -> Result<Self, ()> {
        match s {
            "R" => Ok(Arm::Right),
            "L" => Ok(Arm::Left),
            _ => Err(()),
        }
    }
}

/// One row of `trials_index.csv`: what is known about a trial before its frames are read.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialInfo {
    /// Trial name, the file name without `.csv`, e.g. `ADL001_forward_R_1`.
    pub name: String,
    /// The per-trial file name, e.g. `ADL001_forward_R_1.csv`.
    pub file: String,
    /// The line of this row in the index (1-based; the header is line 1).
    pub index_line: usize,
    /// Participant id, e.g. `ADL001`.
    pub subject: String,
    /// The task.
    pub task: Task,
    /// The reaching arm.
    pub arm: Arm,
    /// Repetition number (1..5, ADL008 has 6 and 7 for some tasks).
    pub repetition: u32,
    /// Number of 100 Hz frames in the trial file.
    pub n_frames: usize,
    /// Duration of the reach, s (time of the last frame).
    pub duration: f64,
    /// Fingertip at the end of the reach, body frame, m.
    pub target_body: Vector3<f64>,
    /// Mean modelled shoulder-centre to elbow-centre distance over the trial, m.
    pub shoulder_elbow_mean: f64,
    /// Mean modelled elbow-centre to wrist-centre distance over the trial, m.
    pub elbow_wrist_mean: f64,
    /// Tape-measured upper-arm length, m (different landmarks from the modelled joint centres).
    pub upper_arm_measured: f64,
    /// Tape-measured forearm length, m.
    pub forearm_measured: f64,
}

impl TrialInfo {
    /// Modelled shoulder-wrist distance of this trial, m: mean shoulder-elbow + mean elbow-wrist.
    pub fn shoulder_wrist(&self) -> f64 {
        self.shoulder_elbow_mean + self.elbow_wrist_mean
    }
}

/// The 100 Hz frames of one trial, positions in the trial's body frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialFrames {
    /// Time of each frame from movement onset, s (strictly increasing, first is 0).
    pub times: Vec<f64>,
    /// Index fingertip marker.
    pub fingertip: Vec<Vector3<f64>>,
    /// Wrist centre (midpoint of the styloids).
    pub wrist: Vec<Vector3<f64>>,
    /// Elbow centre (midpoint of the epicondyles).
    pub elbow: Vec<Vector3<f64>>,
    /// Modelled shoulder (glenohumeral) centre of the reaching arm.
    pub shoulder: Vec<Vector3<f64>>,
}

impl TrialFrames {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are no frames (never true for a parsed trial).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Duration, s: the time of the last frame.
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }
}

/// A data directory: the trial index and where the per-trial files are.
#[derive(Debug, Clone)]
pub struct Dataset {
    root: PathBuf,
    trials: Vec<TrialInfo>,
}

impl Dataset {
    /// Reads `dir/trials_index.csv` (the per-trial files are read on demand by [`Dataset::frames`]).
    ///
    /// # Errors
    /// [`DemosError`] naming the index file and line for any unreadable or malformed row, an unknown
    /// task or arm, a trial listed twice, or a frame count below [`MIN_FRAMES`].
    pub fn load(dir: &Path) -> Result<Self, DemosError> {
        let path = dir.join(INDEX_FILE);
        let text = read_text(&path)?;
        let trials = parse_index(&path, &text)?;
        Ok(Dataset {
            root: dir.to_path_buf(),
            trials,
        })
    }

    /// The data directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Every trial in index order.
    pub fn trials(&self) -> &[TrialInfo] {
        &self.trials
    }

    /// The trials of one arm, in index order.
    pub fn trials_of(&self, arm: Arm) -> impl Iterator<Item = &TrialInfo> {
        self.trials.iter().filter(move |t| t.arm == arm)
    }

    /// The trial called `name` (with or without `.csv`).
    ///
    /// # Errors
    /// [`DemosError::UnknownTrial`] if the index has no such trial.
    pub fn trial(&self, name: &str) -> Result<&TrialInfo, DemosError> {
        let stem = name.strip_suffix(".csv").unwrap_or(name);
        self.trials
            .iter()
            .find(|t| t.name == stem)
            .ok_or_else(|| DemosError::UnknownTrial {
                trial: stem.to_string(),
                path: self.root.join(INDEX_FILE),
            })
    }

    /// Path of a trial's frame file.
    pub fn frames_path(&self, trial: &TrialInfo) -> PathBuf {
        self.root.join(TRIALS_DIR).join(&trial.file)
    }

    /// Reads a trial's frames and checks them against its index row (frame count).
    ///
    /// # Errors
    /// Any parse error of [`parse_trial`], or [`DemosError::FrameCountMismatch`].
    pub fn frames(&self, trial: &TrialInfo) -> Result<TrialFrames, DemosError> {
        let path = self.frames_path(trial);
        let text = read_text(&path)?;
        let frames = parse_trial(&path, &text)?;
        if frames.len() != trial.n_frames {
            return Err(DemosError::FrameCountMismatch {
                path,
                index: self.root.join(INDEX_FILE),
                line: trial.index_line,
                expected: trial.n_frames,
                found: frames.len(),
            });
        }
        Ok(frames)
    }

    /// The subject's modelled shoulder-wrist distance for one arm, m: the mean of
    /// [`TrialInfo::shoulder_wrist`] over all of that subject's trials with that arm.
    ///
    /// A subject's arm does not change between trials, so one length per subject and arm keeps the
    /// scale (and so the scaled targets) of the subject's repetitions comparable; averaging 15 trials
    /// also averages out the joint-centre model's trial-to-trial noise (a few mm).
    /// Returns `None` if the subject has no trial with that arm.
    pub fn subject_shoulder_wrist(&self, subject: &str, arm: Arm) -> Option<f64> {
        let (sum, count) = self
            .trials
            .iter()
            .filter(|t| t.subject == subject && t.arm == arm)
            .fold((0.0, 0usize), |(s, n), t| (s + t.shoulder_wrist(), n + 1));
        (count > 0).then(|| sum / count as f64)
    }

    /// [`Dataset::subject_shoulder_wrist`] of a trial's subject and arm.
    ///
    /// # Errors
    /// [`DemosError::UnknownTrial`] when the index has no trial of that subject and arm.
    pub fn shoulder_wrist_of(&self, trial: &TrialInfo) -> Result<f64, DemosError> {
        self.subject_shoulder_wrist(&trial.subject, trial.arm)
            .ok_or_else(|| DemosError::UnknownTrial {
                trial: trial.name.clone(),
                path: self.root.join(INDEX_FILE),
            })
    }
}

fn read_text(path: &Path) -> Result<String, DemosError> {
    std::fs::read_to_string(path).map_err(|source| DemosError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A CSV table being read: the header's column positions and the data lines with their numbers.
pub(crate) struct Table<'a> {
    path: &'a Path,
    columns: HashMap<String, usize>,
    rows: Vec<(usize, Vec<String>)>,
}

impl<'a> Table<'a> {
    /// Parses `text` with the `csv` crate (RFC 4180: double-quoted fields may hold commas, `""`
    /// escapes and line breaks; `\n` or `\r\n` ends a record); blank lines are skipped and the
    /// first non-blank record is the header. Line numbers are those of the record's first line.
    pub(crate) fn parse(path: &'a Path, text: &str) -> Result<Self, DemosError> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .from_reader(text.as_bytes());
        let mut records = Vec::new();
        for record in reader.records() {
            // the input is a &str and records may differ in length, so the reader has no error
            // left to report but an I/O error of a byte slice, which cannot happen
            let record = record.map_err(|e| DemosError::Malformed {
                path: path.to_path_buf(),
                line: e
                    .position()
                    .map_or(0, |p| usize::try_from(p.line()).unwrap_or(0)),
                column: "(record)".into(),
                value: e.to_string(),
            })?;
            if record.iter().all(|f| f.trim().is_empty()) {
                continue;
            }
            // the line of the record's first byte: csv's position may point at the line break
            // before it (the `\n` of a CRLF, blank lines), and its line count misses one there
            let bytes = text.as_bytes();
            let line = record.position().map_or(0, |p| {
                let mut start = usize::try_from(p.byte())
                    .unwrap_or(bytes.len())
                    .min(bytes.len());
                while start < bytes.len() && matches!(bytes[start], b'\r' | b'\n') {
                    start += 1;
                }
                1 + bytes[..start].iter().filter(|&&b| b == b'\n').count()
            });
            records.push((line, record.iter().map(str::to_string).collect::<Vec<_>>()));
        }
        let mut records = records.into_iter();
        let Some((header_line, names)) = records.next() else {
            return Err(DemosError::Empty {
                path: path.to_path_buf(),
            });
        };
        let mut columns = HashMap::new();
        for (i, name) in names.iter().enumerate() {
            if columns.insert(name.trim().to_string(), i).is_some() {
                return Err(DemosError::DuplicateColumn {
                    path: path.to_path_buf(),
                    line: header_line,
                    column: name.trim().to_string(),
                });
            }
        }
        let width = names.len();
        let mut rows = Vec::new();
        for (line, fields) in records {
            if fields.len() != width {
                return Err(DemosError::FieldCount {
                    path: path.to_path_buf(),
                    line,
                    expected: width,
                    found: fields.len(),
                });
            }
            rows.push((line, fields));
        }
        Ok(Table {
            path,
            columns,
            rows,
        })
    }

    /// Position of a required column (error names the header line, which is line 1 or the first
    /// non-blank one).
    pub(crate) fn column(&self, name: &str) -> Result<usize, DemosError> {
        self.columns
            .get(name)
            .copied()
            .ok_or_else(|| DemosError::MissingColumn {
                path: self.path.to_path_buf(),
                line: 1,
                column: name.to_string(),
            })
    }

    /// The data rows with their 1-based line numbers.
    pub(crate) fn rows(&self) -> &[(usize, Vec<String>)] {
        &self.rows
    }

    /// Parses a finite number from a field.
    pub(crate) fn number(
        &self,
        line: usize,
        fields: &[String],
        column: usize,
        name: &str,
    ) -> Result<f64, DemosError> {
        let raw = fields[column].trim();
        let value: f64 = raw.parse().map_err(|_| DemosError::Malformed {
            path: self.path.to_path_buf(),
            line,
            column: name.to_string(),
            value: raw.to_string(),
        })?;
        if !value.is_finite() {
            return Err(DemosError::NonFinite {
                path: self.path.to_path_buf(),
                line,
                column: name.to_string(),
                value: raw.to_string(),
            });
        }
        Ok(value)
    }

    /// Parses a non-negative integer from a field.
    fn integer(
        &self,
        line: usize,
        fields: &[String],
        column: usize,
        name: &str,
    ) -> Result<usize, DemosError> {
        let raw = fields[column].trim();
        raw.parse().map_err(|_| DemosError::Malformed {
            path: self.path.to_path_buf(),
            line,
            column: name.to_string(),
            value: raw.to_string(),
        })
    }

    /// Three columns `<prefix>_x_mm`, `_y_mm`, `_z_mm` as a vector in metres.
    fn point_mm(
        &self,
        line: usize,
        fields: &[String],
        cols: [usize; 3],
        prefix: &str,
    ) -> Result<Vector3<f64>, DemosError> {
        let mut p = Vector3::zeros();
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            p[k] = self.number(line, fields, cols[k], &format!("{prefix}_{axis}_mm"))? * 1e-3;
        }
        Ok(p)
    }

    fn point_columns(&self, prefix: &str) -> Result<[usize; 3], DemosError> {
        Ok([
            self.column(&format!("{prefix}_x_mm"))?,
            self.column(&format!("{prefix}_y_mm"))?,
            self.column(&format!("{prefix}_z_mm"))?,
        ])
    }
}

/// Parses the text of a trial index (`path` is only used in errors).
///
/// # Errors
/// See [`Dataset::load`].
pub fn parse_index(path: &Path, text: &str) -> Result<Vec<TrialInfo>, DemosError> {
    let table = Table::parse(path, text)?;
    let c_file = table.column("file")?;
    let c_subject = table.column("subject")?;
    let c_task = table.column("task")?;
    let c_arm = table.column("arm")?;
    let c_trial = table.column("trial")?;
    let c_frames = table.column("n_frames")?;
    let c_duration = table.column("duration_s")?;
    let c_target = table.point_columns("target")?;
    let c_se = table.column("sh_elbow_mean_mm")?;
    let c_ew = table.column("elbow_wrist_mean_mm")?;
    let c_ua = table.column("upper_arm_len_mm")?;
    let c_fa = table.column("forearm_len_mm")?;

    let mut trials: Vec<TrialInfo> = Vec::with_capacity(table.rows().len());
    for (line, fields) in table.rows() {
        let line = *line;
        let file = fields[c_file].trim().to_string();
        let Some(name) = file.strip_suffix(".csv").map(str::to_string) else {
            return Err(DemosError::Malformed {
                path: path.to_path_buf(),
                line,
                column: "file".into(),
                value: file,
            });
        };
        if let Some(previous) = trials.iter().find(|t| t.name == name) {
            return Err(DemosError::DuplicateTrial {
                path: path.to_path_buf(),
                line,
                trial: name,
                first_line: previous.index_line,
            });
        }
        let task_raw = fields[c_task].trim();
        let task = task_raw.parse().map_err(|()| DemosError::UnknownTask {
            path: path.to_path_buf(),
            line,
            task: task_raw.to_string(),
        })?;
        let arm_raw = fields[c_arm].trim();
        let arm = arm_raw.parse().map_err(|()| DemosError::UnknownArm {
            path: path.to_path_buf(),
            line,
            arm: arm_raw.to_string(),
        })?;
        let n_frames = table.integer(line, fields, c_frames, "n_frames")?;
        if n_frames < MIN_FRAMES {
            return Err(DemosError::TooFewFrames {
                path: path.to_path_buf(),
                line,
                frames: n_frames,
                min: MIN_FRAMES,
            });
        }
        let positive_mm = |c: usize, name: &str| -> Result<f64, DemosError> {
            let v = table.number(line, fields, c, name)?;
            if v <= 0.0 {
                return Err(DemosError::NotPositive {
                    path: path.to_path_buf(),
                    line,
                    column: name.to_string(),
                    value: v,
                });
            }
            Ok(v * 1e-3)
        };
        let shoulder_elbow_mean = positive_mm(c_se, "sh_elbow_mean_mm")?;
        let elbow_wrist_mean = positive_mm(c_ew, "elbow_wrist_mean_mm")?;
        let upper_arm_measured = positive_mm(c_ua, "upper_arm_len_mm")?;
        let forearm_measured = positive_mm(c_fa, "forearm_len_mm")?;
        let duration = table.number(line, fields, c_duration, "duration_s")?;
        if duration <= 0.0 {
            return Err(DemosError::NotPositive {
                path: path.to_path_buf(),
                line,
                column: "duration_s".into(),
                value: duration,
            });
        }
        trials.push(TrialInfo {
            name,
            file,
            index_line: line,
            subject: fields[c_subject].trim().to_string(),
            task,
            arm,
            repetition: table.integer(line, fields, c_trial, "trial")? as u32,
            n_frames,
            duration,
            target_body: table.point_mm(line, fields, c_target, "target")?,
            shoulder_elbow_mean,
            elbow_wrist_mean,
            upper_arm_measured,
            forearm_measured,
        });
    }
    Ok(trials)
}

/// Parses the text of one trial file (`path` is only used in errors).
///
/// # Errors
/// [`DemosError`] naming `path` and the line: missing column, wrong field count, unparsable or
/// non-finite number, a first time other than 0 or a time that does not increase, or fewer than
/// [`MIN_FRAMES`] frames.
pub fn parse_trial(path: &Path, text: &str) -> Result<TrialFrames, DemosError> {
    let table = Table::parse(path, text)?;
    let c_time = table.column("time_s")?;
    let c_tip = table.point_columns("fingertip")?;
    let c_wrist = table.point_columns("wrist")?;
    let c_elbow = table.point_columns("elbow")?;
    let c_shoulder = table.point_columns("shoulder")?;
    let n = table.rows().len();
    let mut frames = TrialFrames {
        times: Vec::with_capacity(n),
        fingertip: Vec::with_capacity(n),
        wrist: Vec::with_capacity(n),
        elbow: Vec::with_capacity(n),
        shoulder: Vec::with_capacity(n),
    };
    for (line, fields) in table.rows() {
        let line = *line;
        let t = table.number(line, fields, c_time, "time_s")?;
        match frames.times.last() {
            None if t.abs() > 1e-9 => {
                return Err(DemosError::BadTime {
                    path: path.to_path_buf(),
                    line,
                    time: t,
                    previous: None,
                });
            }
            Some(&prev) if t <= prev => {
                return Err(DemosError::BadTime {
                    path: path.to_path_buf(),
                    line,
                    time: t,
                    previous: Some(prev),
                });
            }
            _ => {}
        }
        frames.times.push(t);
        frames
            .fingertip
            .push(table.point_mm(line, fields, c_tip, "fingertip")?);
        frames
            .wrist
            .push(table.point_mm(line, fields, c_wrist, "wrist")?);
        frames
            .elbow
            .push(table.point_mm(line, fields, c_elbow, "elbow")?);
        frames
            .shoulder
            .push(table.point_mm(line, fields, c_shoulder, "shoulder")?);
    }
    if n < MIN_FRAMES {
        let last_line = table.rows().last().map_or(1, |(l, _)| *l);
        return Err(DemosError::TooFewFrames {
            path: path.to_path_buf(),
            line: last_line,
            frames: n,
            min: MIN_FRAMES,
        });
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "time_s,fingertip_speed_mm_s,fingertip_x_mm,fingertip_y_mm,fingertip_z_mm,\
wrist_x_mm,wrist_y_mm,wrist_z_mm,elbow_x_mm,elbow_y_mm,elbow_z_mm,shoulder_x_mm,shoulder_y_mm,shoulder_z_mm";

    fn trial_text(rows: usize) -> String {
        let mut s = String::from(HEADER);
        s.push('\n');
        for i in 0..rows {
            s.push_str(&format!(
                "{:.2},1.0,{},600.0,-300.0,200.0,450.0,-280.0,220.0,200.0,-250.0,190.0,0.0,-10.0\n",
                i as f64 * 0.01,
                100.0 + i as f64
            ));
        }
        s
    }

    #[test]
    fn a_trial_reads_in_metres() {
        let f = parse_trial(Path::new("t.csv"), &trial_text(12)).expect("valid trial");
        assert_eq!(f.len(), 12);
        assert!((f.fingertip[3].x - 0.103).abs() < 1e-12);
        assert!((f.elbow[0].z + 0.25).abs() < 1e-12);
        assert!((f.duration() - 0.11).abs() < 1e-12);
    }

    #[test]
    fn a_malformed_number_names_file_line_and_column() {
        let mut lines: Vec<String> = trial_text(12).lines().map(String::from).collect();
        lines[3] = lines[3].replacen("450.0", "4x0", 1);
        let e = parse_trial(Path::new("dir/t.csv"), &lines.join("\n")).unwrap_err();
        // the third data row is line 4 (the header is line 1)
        assert!(
            matches!(&e, DemosError::Malformed { line: 4, column, .. } if column == "wrist_y_mm"),
            "{e:?}"
        );
        assert!(e.to_string().starts_with("dir/t.csv:4:"), "{e}");
    }

    #[test]
    fn crlf_ends_blank_lines_and_quoted_line_breaks_keep_the_line_numbers() {
        // CRLF line ends and blank lines (the header is line 1, two blank lines follow it)
        let lines: Vec<String> = trial_text(12).lines().map(String::from).collect();
        let mut text = format!("{}\r\n\r\n\r\n", lines[0]);
        for (i, l) in lines[1..].iter().enumerate() {
            let l = if i == 2 {
                l.replacen("450.0", "4x0", 1)
            } else {
                l.clone()
            };
            text.push_str(&l);
            text.push_str("\r\n");
        }
        let e = parse_trial(Path::new("t.csv"), &text).unwrap_err();
        assert!(
            matches!(&e, DemosError::Malformed { line: 6, column, value, .. }
                if column == "wrist_y_mm" && value == "4x0"),
            "{e:?}"
        );
        // a quoted field with a line break is one field; the next record starts on line 4
        let table = Table::parse(Path::new("i.csv"), "a,b\n\"x\ny\",1\nz,2\n").expect("table");
        assert_eq!(
            table.rows()[0],
            (2, vec!["x\ny".to_string(), "1".to_string()])
        );
        assert_eq!(table.rows()[1], (4, vec!["z".to_string(), "2".to_string()]));
    }

    #[test]
    fn a_non_finite_value_is_refused() {
        let mut lines: Vec<String> = trial_text(12).lines().map(String::from).collect();
        lines[5] = lines[5].replacen("-300.0", "NaN", 1);
        let e = parse_trial(Path::new("t.csv"), &lines.join("\n")).unwrap_err();
        assert!(
            matches!(&e, DemosError::NonFinite { line: 6, column, .. } if column == "fingertip_z_mm"),
            "{e:?}"
        );
    }

    #[test]
    fn a_missing_column_is_named() {
        let text = trial_text(12).replace("elbow_y_mm", "elbow_q_mm");
        let e = parse_trial(Path::new("t.csv"), &text).unwrap_err();
        assert!(
            matches!(&e, DemosError::MissingColumn { line: 1, column, .. } if column == "elbow_y_mm"),
            "{e:?}"
        );
    }

    #[test]
    fn a_short_row_is_refused_with_its_line() {
        let mut lines: Vec<String> = trial_text(12).lines().map(String::from).collect();
        lines[8] = "0.07,1.0,2.0".into();
        let e = parse_trial(Path::new("t.csv"), &lines.join("\n")).unwrap_err();
        assert!(
            matches!(
                e,
                DemosError::FieldCount {
                    line: 9,
                    expected: 14,
                    found: 3,
                    ..
                }
            ),
            "{e:?}"
        );
    }

    #[test]
    fn a_trial_of_a_few_frames_is_refused() {
        let e = parse_trial(Path::new("t.csv"), &trial_text(4)).unwrap_err();
        assert!(
            matches!(
                e,
                DemosError::TooFewFrames {
                    frames: 4,
                    line: 5,
                    ..
                }
            ),
            "{e:?}"
        );
    }

    #[test]
    fn time_must_start_at_zero_and_increase() {
        let mut lines: Vec<String> = trial_text(12).lines().map(String::from).collect();
        lines[4] = lines[4].replacen("0.03", "0.01", 1);
        let e = parse_trial(Path::new("t.csv"), &lines.join("\n")).unwrap_err();
        assert!(
            matches!(
                e,
                DemosError::BadTime {
                    line: 5,
                    previous: Some(_),
                    ..
                }
            ),
            "{e:?}"
        );
    }

    const INDEX_HEADER: &str = "file,subject,task,arm,trial,n_frames,duration_s,target_x_mm,target_y_mm,\
target_z_mm,sh_elbow_mean_mm,elbow_wrist_mean_mm,upper_arm_len_mm,forearm_len_mm,angles_note";

    #[test]
    fn index_rows_parse_and_quoted_notes_may_hold_commas() {
        let text = format!(
            "{INDEX_HEADER}\nS1_forward_R_1.csv,S1,forward,R,1,100,0.99,100,600,-300,300,250,310,260,\"a, b\"\n"
        );
        let t = parse_index(Path::new("i.csv"), &text).expect("valid index");
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].name, "S1_forward_R_1");
        assert_eq!(t[0].arm, Arm::Right);
        assert_eq!(t[0].task, Task::Forward);
        assert_eq!(t[0].index_line, 2);
        assert!((t[0].shoulder_wrist() - 0.55).abs() < 1e-12);
        assert!((t[0].target_body - Vector3::new(0.1, 0.6, -0.3)).norm() < 1e-12);
    }

    #[test]
    fn an_unknown_arm_names_the_index_line() {
        let text = format!(
            "{INDEX_HEADER}\nS1_forward_R_1.csv,S1,forward,R,1,100,0.99,100,600,-300,300,250,310,260,\n\
             S1_forward_X_1.csv,S1,forward,X,1,100,0.99,100,600,-300,300,250,310,260,\n"
        );
        let e = parse_index(Path::new("i.csv"), &text).unwrap_err();
        assert!(
            matches!(&e, DemosError::UnknownArm { line: 3, arm, .. } if arm == "X"),
            "{e:?}"
        );
        assert_eq!(e.to_string(), "i.csv:3: unknown arm `X` (expected R or L)");
    }

    #[test]
    fn an_unknown_task_and_a_duplicate_trial_are_refused() {
        let row = "S1_forward_R_1.csv,S1,forward,R,1,100,0.99,100,600,-300,300,250,310,260,";
        let text = format!("{INDEX_HEADER}\n{row}\n{row}\n");
        let e = parse_index(Path::new("i.csv"), &text).unwrap_err();
        assert!(
            matches!(
                e,
                DemosError::DuplicateTrial {
                    line: 3,
                    first_line: 2,
                    ..
                }
            ),
            "{e:?}"
        );
        let text = format!("{INDEX_HEADER}\n{}\n", row.replace(",forward,", ",comb,"));
        let e = parse_index(Path::new("i.csv"), &text).unwrap_err();
        assert!(
            matches!(e, DemosError::UnknownTask { line: 2, .. }),
            "{e:?}"
        );
    }
}
