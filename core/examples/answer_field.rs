//! The answer field's figures (docs/RESULTS.md, "Evolution that keeps the human"): fitted on the
//! leave-one-subject-out answers of a human database and applied online, measured fitted on all
//! answers, cross-validated by subject, and on people the database has never seen.
//!
//! `cargo run --release -p evomotion-core --example answer_field -- HUMAN.json SEEN.json NEW.json
//! WEIGHT GAMMA SPREAD FUNCTIONS`: `HUMAN` the database of every person (`db_snapshots/human.json`),
//! `SEEN` and `NEW` the split of `scripts/against_peers.sh` (`demos import --exclude-subjects
//! ADL009,ADL010,ADL011,ADL012 --structure general:9` and `--subjects …`), `WEIGHT` the hand weight
//! ω (N·m/m), `GAMMA` the jerk weight γ, `SPREAD` one of `constant`, `linear`, `quadratic`,
//! `cubic`, `FUNCTIONS` per joint (1–6).
//!
//! `… --example answer_field -- bake HUMAN.json OUT.json ROUNDS WEIGHT GAMMA SPREAD FUNCTIONS`
//! writes the database with the field baked into its primitives (`evolve::field::bake_field`),
//! for `evomotion quality loso|holdout --snapshot OUT.json`.

use std::path::Path;

use evomotion_core::correct::{OptimizerOptions, Smoothing};
use evomotion_core::evolve::field::{
    FieldMeasure, FieldSettings, Spread, bake_field, cross_validate_field, field_cases, fit_field,
    measure_field,
};
use evomotion_core::snapshot::Snapshot;

fn line(name: &str, m: &FieldMeasure, people_before: f64) {
    println!(
        "{name}: {} answers, hand to people {:.2} mm ({:.3}x), to the human answers {:.2} mm, \
         torque {:.3} ({:.3}x the quintic), roughness <= {:.3}",
        m.answers,
        m.people_mm,
        m.people_mm / people_before,
        m.anchor_mm,
        m.torque,
        m.torque / m.quintic_torque,
        m.roughness
    );
}

fn settings(weight: &str, gamma: &str, spread: &str, functions: &str) -> FieldSettings {
    let spread = match spread {
        "constant" => Spread::Constant,
        "linear" => Spread::Linear,
        "quadratic" => Spread::Quadratic,
        "cubic" => Spread::Cubic,
        other => panic!("unknown spread {other}"),
    };
    FieldSettings {
        hand_weight: weight.parse().expect("WEIGHT is a number"),
        functions: functions.parse().expect("FUNCTIONS is a whole number"),
        smoothing: Smoothing::Jerk(gamma.parse().expect("GAMMA is a number")),
        spread,
        knot_stride: 2,
        weight_scale: 1.0,
    }
}

fn load(path: &str) -> Snapshot {
    Snapshot::load(Path::new(path)).expect("the snapshot loads")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let options = OptimizerOptions {
        tolerance: 1e-7,
        max_iterations: 60,
        ..OptimizerOptions::default()
    };
    if let [mode, human, out, rounds, weight, gamma, spread, functions] = args.as_slice()
        && mode == "bake"
    {
        let human = load(human);
        let settings = settings(weight, gamma, spread, functions);
        let rounds = rounds.parse().expect("ROUNDS is a whole number");
        let (database, record) =
            bake_field(human.model(), human.database(), &settings, &options, rounds)
                .expect("baked");
        for (i, r) in record.iter().enumerate() {
            println!(
                "round {}: {} primitives changed; answers {:.3} -> {:.3} (modelled), {:.2} -> {:.2} mm \
                 from the human answers",
                i + 1,
                r.changed,
                r.before.torque,
                r.modelled.torque,
                r.before.anchor_mm,
                r.modelled.anchor_mm
            );
        }
        human
            .derive(
                Some("answer-field".into()),
                "answer field".into(),
                database,
                None,
            )
            .expect("a snapshot")
            .save_atomic(Path::new(out))
            .expect("written");
        return;
    }
    let [human, seen, new, weight, gamma, spread, functions] = args.as_slice() else {
        eprintln!(
            "usage: answer_field HUMAN SEEN NEW WEIGHT GAMMA SPREAD FUNCTIONS, or answer_field \
             bake HUMAN OUT ROUNDS WEIGHT GAMMA SPREAD FUNCTIONS"
        );
        std::process::exit(2);
    };
    let settings = settings(weight, gamma, spread, functions);
    let spread = settings.spread;
    let human = load(human);
    let model = human.model();
    let db = human.database();
    let cases = field_cases(model, db, db, db, true, spread).expect("the answers");
    let all: Vec<_> = cases.iter().collect();
    let base = measure_field(model, &all, None).expect("measured");
    let fitted = fit_field(model, &all, &settings, &options).expect("fitted");
    line("LOSO, the human database", &base, base.people_mm);
    line(
        "LOSO, the field fitted on every answer",
        &measure_field(model, &all, Some(&fitted)).expect("measured"),
        base.people_mm,
    );
    line(
        "LOSO, the field fitted without the subject",
        &cross_validate_field(model, &cases, &settings, &options).expect("cross-validated"),
        base.people_mm,
    );
    let (seen, new) = (load(seen), load(new));
    let train = field_cases(
        model,
        seen.database(),
        seen.database(),
        seen.database(),
        true,
        spread,
    )
    .expect("the answers");
    let test = field_cases(
        model,
        seen.database(),
        seen.database(),
        new.database(),
        false,
        spread,
    )
    .expect("the answers");
    let field = fit_field(
        model,
        &train.iter().collect::<Vec<_>>(),
        &settings,
        &options,
    )
    .expect("fitted");
    let test: Vec<_> = test.iter().collect();
    let unseen = measure_field(model, &test, None).expect("measured");
    line(
        "unseen people, the 8 people's database",
        &unseen,
        unseen.people_mm,
    );
    line(
        "unseen people, the field fitted on the 8 people",
        &measure_field(model, &test, Some(&field)).expect("measured"),
        unseen.people_mm,
    );
}
