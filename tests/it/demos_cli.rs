//! `evomotion demos ...` end to end through the binary, into temporary folders.

use std::path::{Path, PathBuf};
use std::process::Command;

use evomotion::snapshot::Snapshot;

fn evomotion() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_evomotion"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("evomotion-demos-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn demos_import_writes_a_snapshot_that_loads() {
    let dir = temp_dir("import");
    let out = dir.join("human.json");
    let run = evomotion()
        .args(["demos", "import", "--out"])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&run.stdout).expect("json on stdout");
    assert_eq!(report["primitives"], 36);
    assert_eq!(report["import"]["summary_all_trials"]["trials"], 180);
    let snapshot = Snapshot::load(&out).expect("the written snapshot loads and verifies");
    assert_eq!(snapshot.database().len(), 36);
    assert!(
        snapshot
            .database()
            .primitives()
            .iter()
            .all(|p| p.cost() > 0.0 && p.condition().iter().all(|c| c.is_finite()))
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A malformed trial row fails the import with the file and line, and nothing is written.
#[test]
fn a_malformed_trial_fails_with_file_and_line_and_writes_nothing() {
    let dir = temp_dir("bad");
    let data = dir.join("data");
    std::fs::create_dir_all(data.join("trials")).expect("dirs");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/human-reaching/ue-adl-database");
    let index = std::fs::read_to_string(src.join("trials_index.csv")).expect("index");
    let mut lines = index.lines();
    let header = lines.next().expect("header");
    let first = lines.next().expect("row");
    std::fs::write(
        data.join("trials_index.csv"),
        format!("{header}\n{first}\n"),
    )
    .expect("write");
    let file = first.split(',').next().expect("file column");
    let trial = std::fs::read_to_string(src.join("trials").join(file)).expect("trial");
    let mut rows: Vec<String> = trial.lines().map(String::from).collect();
    rows[7] = rows[7].replacen(',', ",oops", 3);
    std::fs::write(data.join("trials").join(file), rows.join("\n")).expect("write");
    let out = dir.join("human.json");
    let run = evomotion()
        .args(["demos", "import", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains(&format!("{file}:8:")), "{err}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demos_show_and_plot_describe_one_trial() {
    let dir = temp_dir("plot");
    let svg = dir.join("t.svg");
    let run = evomotion()
        .args(["demos", "plot", "--trial", "ADL002_across_R_3", "--out"])
        .arg(&svg)
        .output()
        .expect("runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = std::fs::read_to_string(&svg).expect("svg written");
    assert!(text.starts_with("<svg") && text.contains("robot fingertip"));
    let run = evomotion()
        .args(["demos", "show", "--trial", "ADL002_across_R_3"])
        .output()
        .expect("runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).expect("json");
    assert_eq!(v["trial"]["trial"], "ADL002_across_R_3");
    assert_eq!(v["grid_samples"].as_array().map(Vec::len), Some(101));
    let run = evomotion()
        .args(["demos", "show", "--trial", "nope"])
        .output()
        .expect("runs");
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("no trial `nope`"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A user's joint trajectories (JSON) import into a snapshot; a wrong one is refused by id.
#[test]
fn demos_import_joints_from_json() {
    let dir = temp_dir("joints");
    // a reach made from a retargeted demonstration's own grid samples
    let show = evomotion()
        .args(["demos", "show", "--trial", "ADL003_forward_R_2"])
        .output()
        .expect("runs");
    assert!(show.status.success());
    let v: serde_json::Value = serde_json::from_slice(&show.stdout).expect("json");
    let samples = v["grid_samples"].clone();
    let target = v["trial"]["condition"].clone();
    let duration = v["trial"]["duration"].clone();
    let file = dir.join("mine.json");
    let body = serde_json::json!({
        "primitives": [
            {"id": "a", "target": target, "duration": duration, "samples": samples},
            {"id": "b", "target": target, "duration": duration, "samples": samples},
        ]
    });
    std::fs::write(&file, body.to_string()).expect("write");
    let out = dir.join("mine_snapshot.json");
    let run = evomotion()
        .args(["demos", "import", "--structure", "general:2", "--joints"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let snapshot = Snapshot::load(&out).expect("loads");
    assert_eq!(snapshot.database().len(), 2);

    let mut wrong = body.clone();
    wrong["primitives"][1]["target"] = serde_json::json!([0.0, 0.0, 0.0]);
    std::fs::write(&file, wrong.to_string()).expect("write");
    let out2 = dir.join("never.json");
    let run = evomotion()
        .args(["demos", "import", "--joints"])
        .arg(&file)
        .arg("--out")
        .arg(&out2)
        .output()
        .expect("runs");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("primitive 2 (`b`)") && err.contains("from the target"),
        "{err}"
    );
    assert!(!out2.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--subjects` and `--exclude-subjects` split the people (for held-out evaluations); an unknown
/// subject is refused by name and nothing is written.
#[test]
fn demos_import_splits_by_subject() {
    let dir = temp_dir("subjects");
    let import = |flag: &str, name: &str| {
        let out = dir.join(name);
        let run = evomotion()
            .args(["demos", "import", flag, "ADL011,ADL012", "--out"])
            .arg(&out)
            .output()
            .expect("runs");
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        Snapshot::load(&out).expect("the written snapshot loads")
    };
    let subject = |id: &str| id.split('_').next().unwrap_or_default().to_owned();
    let two = import("--subjects", "two.json");
    let rest = import("--exclude-subjects", "rest.json");
    assert_eq!((two.database().len(), rest.database().len()), (6, 30));
    assert!(
        two.database()
            .primitives()
            .iter()
            .all(|p| ["ADL011", "ADL012"].contains(&subject(p.id()).as_str()))
    );
    assert!(
        rest.database()
            .primitives()
            .iter()
            .all(|p| !["ADL011", "ADL012"].contains(&subject(p.id()).as_str()))
    );
    let out = dir.join("nobody.json");
    let run = evomotion()
        .args(["demos", "import", "--subjects", "ADL099", "--out"])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("\"ADL099\" has no right-arm trials"));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
