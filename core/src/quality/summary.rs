//! Means per subject and over all reaches, outside methods' answers added as peers, and the
//! Markdown tables.

use std::collections::BTreeMap;

use nalgebra::DMatrix;

use super::case::Evaluated;
use super::paths::{fingertip_chord_distance, fingertip_path_distance, roughness};
use super::peers::{self, CaseExport, PEER_END_TOLERANCE, PeerError, PeerFile};
use super::{LosoCase, LosoReport, LosoSummary, PeerMeasures, PeerSummary, QualityError};
use crate::database::torque_cost;
use crate::motion::{GRID_SAMPLES, Trajectory, rms_joint_distance};
use crate::robot::RobotModel;

/// A row of the methods table: label, generated, minimum jerk, a peer's value, real, another person.
type MethodsRow = (
    &'static str,
    f64,
    f64,
    fn(&PeerSummary) -> f64,
    String,
    String,
);

fn summarize(subject: &str, cases: &[&LosoCase]) -> Option<LosoSummary> {
    if cases.is_empty() {
        return None;
    }
    let n = cases.len() as f64;
    let mean = |f: &dyn Fn(&LosoCase) -> f64| cases.iter().map(|c| f(c)).sum::<f64>() / n;
    let others: Vec<f64> = cases.iter().filter_map(|c| c.chord_other_person).collect();
    // a peer's mean only over a set where every case has its answer (add_peer sees to that)
    let names: Vec<&String> = cases[0].peers.keys().collect();
    let peers = names
        .into_iter()
        .filter(|name| cases.iter().all(|c| c.peers.contains_key(*name)))
        .map(|name| {
            let of = |f: fn(&PeerMeasures) -> f64| mean(&|c: &LosoCase| f(&c.peers[name]));
            let summary = PeerSummary {
                rms: of(|p| p.rms),
                path: of(|p| p.path),
                chord: of(|p| p.chord),
                torque: of(|p| p.torque),
                roughness: of(|p| p.roughness),
            };
            (name.clone(), summary)
        })
        .collect();
    Some(LosoSummary {
        subject: subject.to_owned(),
        cases: cases.len(),
        rms_generated: mean(&|c| c.rms_generated),
        rms_min_jerk: mean(&|c| c.rms_min_jerk),
        path_generated: mean(&|c| c.path_generated),
        path_min_jerk: mean(&|c| c.path_min_jerk),
        torque_generated: mean(&|c| c.torque_generated),
        torque_min_jerk: mean(&|c| c.torque_min_jerk),
        torque_real: mean(&|c| c.torque_real),
        chord_generated: mean(&|c| c.chord_generated),
        chord_min_jerk: mean(&|c| c.chord_min_jerk),
        roughness_generated: mean(&|c| c.roughness_generated),
        roughness_min_jerk: mean(&|c| c.roughness_min_jerk),
        roughness_real: mean(&|c| c.roughness_real),
        chord_other_person: (!others.is_empty())
            .then(|| others.iter().sum::<f64>() / others.len() as f64),
        other_person_cases: others.len(),
        peers,
    })
}

/// Per-subject means in `subjects` order, then the mean over all (subject `all`).
fn summaries(subjects: &[String], cases: &[LosoCase]) -> Vec<LosoSummary> {
    let mut summaries: Vec<LosoSummary> = subjects
        .iter()
        .filter_map(|s| {
            let own: Vec<&LosoCase> = cases.iter().filter(|c| &c.subject == s).collect();
            summarize(s, &own)
        })
        .collect();
    let all: Vec<&LosoCase> = cases.iter().collect();
    summaries.extend(summarize("all", &all));
    summaries
}

impl LosoReport {
    /// A report from its cases: per-subject means in `subjects` order, then the mean over all.
    pub(super) fn new(structure: &str, subjects: Vec<String>, out: Evaluated) -> Self {
        LosoReport {
            structure: structure.to_owned(),
            summaries: summaries(&subjects, &out.cases),
            cases: out.cases,
            failures: out.failures,
            peers: BTreeMap::new(),
            subjects,
            records: out.records,
            training: out.training,
        }
    }

    /// What an outside method needs to answer every case of this report (`--cases-out`): per case
    /// the fold, the training primitives' keys, `q0`, the chosen `qf`, the duration; each training
    /// primitive's samples once. `model` names the joints.
    pub fn case_export(&self, model: &RobotModel) -> CaseExport {
        CaseExport {
            format: peers::CASES_FORMAT.to_owned(),
            structure: self.structure.clone(),
            grid_samples: GRID_SAMPLES,
            joint_names: model.joint_names().to_vec(),
            primitives: self.training.values().cloned().collect(),
            cases: self.records.iter().map(|r| r.input.clone()).collect(),
        }
    }

    /// Adds an outside method's answers as the peer `name`: every case must have exactly one
    /// answer (101 knots of the robot's joints, finite) that starts at the case's `q0` and ends at
    /// its `qf` within [`PEER_END_TOLERANCE`]; each is measured as the generated motion is (RMS joint
    /// and fingertip distances to the real reach, chord-removed distance, torque cost, squared jerk,
    /// roughness at 100 Hz) and the summaries gain the peer's means.
    ///
    /// # Errors
    /// [`QualityError::Peer`] for a name that is empty or taken, a file of another format, a case
    /// without an answer, an answer to no case, a duplicate, a wrong shape, a value that is not
    /// finite, or ends away from the case's postures; robot and motion errors of the measures. The
    /// report is unchanged on error.
    pub fn add_peer(
        &mut self,
        model: &RobotModel,
        name: &str,
        file: &PeerFile,
    ) -> Result<(), QualityError> {
        if name.is_empty() || self.peers.contains_key(name) {
            return Err(PeerError::Name {
                peer: name.to_owned(),
            }
            .into());
        }
        let mut answers = file.by_case(name, model.nv())?;
        let mut data = model.make_data();
        let mut measured = Vec::with_capacity(self.records.len());
        for record in &self.records {
            let input = &record.input;
            let answer = answers
                .remove(&(input.subject.clone(), input.primitive.clone()))
                .ok_or_else(|| PeerError::Missing {
                    peer: name.to_owned(),
                    subject: input.subject.clone(),
                    primitive: input.primitive.clone(),
                })?;
            let samples = DMatrix::from_fn(GRID_SAMPLES, model.nv(), |k, j| answer.samples[k][j]);
            for (which, row, posture) in [
                ("starts", 0, &input.q0),
                ("ends", GRID_SAMPLES - 1, &input.qf),
            ] {
                let gap = (0..model.nv())
                    .map(|j| (samples[(row, j)] - posture[j]).abs())
                    .fold(0.0, f64::max);
                if gap > PEER_END_TOLERANCE {
                    return Err(PeerError::Ends {
                        peer: name.to_owned(),
                        primitive: input.primitive.clone(),
                        which,
                        gap,
                    }
                    .into());
                }
            }
            let trajectory = Trajectory::new(input.duration, samples)?;
            let real = &record.real;
            measured.push(PeerMeasures {
                rms: rms_joint_distance(trajectory.samples(), real),
                path: fingertip_path_distance(model, &mut data, trajectory.samples(), real)?,
                chord: fingertip_chord_distance(model, &mut data, trajectory.samples(), real)?,
                torque: torque_cost(model, &mut data, &trajectory)?,
                jerk: trajectory.squared_jerk_cost(),
                roughness: roughness(&trajectory)?,
            });
        }
        if let Some(((subject, primitive), _)) = answers.into_iter().next() {
            return Err(PeerError::Unknown {
                peer: name.to_owned(),
                subject,
                primitive,
            }
            .into());
        }
        for (case, m) in self.cases.iter_mut().zip(measured) {
            case.peers.insert(name.to_owned(), m);
        }
        self.peers.insert(name.to_owned(), file.method.clone());
        self.summaries = summaries(&self.subjects, &self.cases);
        Ok(())
    }

    /// The summaries as Markdown (distances in degrees and millimetres): the per-subject table,
    /// then the mean over all reaches per method (generated, minimum jerk, each peer, the real
    /// reach, another person doing the same task).
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!(
            "structure `{}`; {} reaches, {} refused\n\n",
            self.structure,
            self.cases.len(),
            self.failures.len()
        ));
        out.push_str("| subject | reaches | RMS joint dist. generated (°) | min-jerk (°) | fingertip path dist. generated (mm) | min-jerk (mm) | torque cost generated | min-jerk | real |\n");
        out.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        for s in &self.summaries {
            out.push_str(&format!(
                "| {} | {} | {:.2} | {:.2} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} |\n",
                s.subject,
                s.cases,
                s.rms_generated.to_degrees(),
                s.rms_min_jerk.to_degrees(),
                s.path_generated * 1e3,
                s.path_min_jerk * 1e3,
                s.torque_generated,
                s.torque_min_jerk,
                s.torque_real
            ));
        }
        if let Some(all) = self.summaries.last() {
            out.push('\n');
            out.push_str(&self.methods_table(all));
        }
        out
    }

    /// One summary as a table of methods (columns) and measures (rows).
    fn methods_table(&self, s: &LosoSummary) -> String {
        let peers: Vec<(&String, &PeerSummary)> = s.peers.iter().collect();
        let mut out = format!(
            "| mean over {} reaches | generated | minimum jerk (quintic)",
            s.cases
        );
        for (name, _) in &peers {
            out.push_str(&format!(" | {name}"));
        }
        out.push_str(" | real | another person, same task |\n|---|---:|---:|");
        out.push_str(&"---:|".repeat(peers.len() + 2));
        out.push('\n');
        let other = |f: f64| format!("{f:.1} ({} reaches)", s.other_person_cases);
        let rows: [MethodsRow; 5] = [
            (
                "fingertip path distance to the real reach, chord-removed RMS (mm)",
                s.chord_generated * 1e3,
                s.chord_min_jerk * 1e3,
                |p| p.chord * 1e3,
                "0".to_owned(),
                s.chord_other_person
                    .map_or_else(String::new, |c| other(c * 1e3)),
            ),
            (
                "fingertip path distance to the real reach, mean (mm)",
                s.path_generated * 1e3,
                s.path_min_jerk * 1e3,
                |p| p.path * 1e3,
                "0".to_owned(),
                String::new(),
            ),
            (
                "RMS joint distance to the real reach (°)",
                s.rms_generated.to_degrees(),
                s.rms_min_jerk.to_degrees(),
                |p| p.rms.to_degrees(),
                "0".to_owned(),
                String::new(),
            ),
            (
                "torque cost ½∫‖τ‖²dt (N²m²s)",
                s.torque_generated,
                s.torque_min_jerk,
                |p| p.torque,
                format!("{:.2}", s.torque_real),
                String::new(),
            ),
            (
                "acceleration roughness at 100 Hz",
                s.roughness_generated,
                s.roughness_min_jerk,
                |p| p.roughness,
                format!("{:.2}", s.roughness_real),
                String::new(),
            ),
        ];
        for (label, generated, min_jerk, peer, real, other) in rows {
            out.push_str(&format!("| {label} | {generated:.2} | {min_jerk:.2}"));
            for (_, p) in &peers {
                out.push_str(&format!(" | {:.2}", peer(p)));
            }
            out.push_str(&format!(" | {real} | {other} |\n"));
        }
        out
    }
}
