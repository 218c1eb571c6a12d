//! `evomotion snapshot inspect|verify|restructure`, end to end through the real binary on a fixture
//! snapshot generated here.

use crate::synthetic;

use std::path::Path;
use std::process::{Command, Output};

use evomotion::database::StructureSpec;
use evomotion::snapshot::Snapshot;
use serde_json::Value;

fn evomotion(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(args)
        .output()
        .expect("the evomotion binary runs")
}

fn stdout_json(output: &Output) -> Value {
    serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {}\nstderr: {}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        )
    })
}

fn fixture(dir: &Path) -> (std::path::PathBuf, Snapshot) {
    let snapshot = synthetic::snapshot(30, StructureSpec::General { k: 6 });
    let path = dir.join("fixture.json");
    snapshot.save_atomic(&path).unwrap();
    (path, snapshot)
}

#[test]
fn inspect_prints_robot_structure_primitives_sizes_and_history() {
    let dir = tempfile::tempdir().unwrap();
    let (path, snapshot) = fixture(dir.path());
    let out = evomotion(&["snapshot", "inspect", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = stdout_json(&out);
    assert_eq!(summary["id"], "fixture-1");
    assert_eq!(summary["checksum"], snapshot.checksum());
    assert_eq!(summary["robot"]["name"], snapshot.robot().name.as_str());
    assert_eq!(summary["robot"]["joints"], 7);
    assert_eq!(summary["structure"]["spec"], "general:6");
    assert_eq!(summary["primitives"]["count"], 30);
    assert_eq!(summary["primitives"]["evolved"], 10);
    assert_eq!(
        summary["sizes"]["bytes"],
        std::fs::metadata(&path).unwrap().len()
    );
    assert_eq!(summary["history"][1]["survivors"], 10);
}

#[test]
fn verify_says_ok_for_a_good_file_and_names_the_problem_of_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let (path, snapshot) = fixture(dir.path());
    let out = evomotion(&["snapshot", "verify", path.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = stdout_json(&out);
    assert_eq!(report["ok"], true);
    assert_eq!(report["checksum"], snapshot.checksum());

    let mut value: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    value["primitives"][7]["samples"][3] = serde_json::json!([0.0, 0.0]);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, serde_json::to_vec(&value).unwrap()).unwrap();
    let out = evomotion(&["snapshot", "verify", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let report = stdout_json(&out);
    assert_eq!(report["ok"], false);
    let error = report["error"].as_str().unwrap();
    assert!(error.contains("primitives[7].samples[3]"), "{error}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("primitives[7].samples[3]"));

    let missing = dir.path().join("missing.json");
    let out = evomotion(&["snapshot", "verify", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stdout_json(&out)["error"]
            .as_str()
            .unwrap()
            .contains("missing.json")
    );
}

#[test]
fn restructure_writes_a_verified_smaller_child_snapshot() {
    let dir = tempfile::tempdir().unwrap();
    let (path, snapshot) = fixture(dir.path());
    let out_path = dir.path().join("type1.json");
    let out = evomotion(&[
        "snapshot",
        "restructure",
        "--from",
        path.to_str().unwrap(),
        "--structure",
        "type1",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = stdout_json(&out);
    assert_eq!(report["structure"], "clustered:3x2x1:3");
    assert_eq!(report["parent_id"], "fixture-1");
    let child = Snapshot::load(&out_path).unwrap();
    assert_eq!(child.parent_id(), Some("fixture-1"));
    assert!(child.database().len() <= 18 && child.database().len() < snapshot.database().len());
    assert_eq!(report["primitives"], child.database().len());
    assert_eq!(child.evolution(), snapshot.evolution());
    // every kept primitive is one of the source's, unchanged
    for p in child.database().primitives() {
        let i = snapshot.database().index_of(p.id()).unwrap();
        assert_eq!(
            p.trajectory().samples(),
            snapshot.database().primitives()[i].trajectory().samples()
        );
    }
    // and back to general over what was kept
    let general_path = dir.path().join("general.json");
    let out = evomotion(&[
        "snapshot",
        "restructure",
        "--from",
        out_path.to_str().unwrap(),
        "--structure",
        "general:4",
        "--out",
        general_path.to_str().unwrap(),
        "--id",
        "back-to-general",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let back = Snapshot::load(&general_path).unwrap();
    assert_eq!(back.id(), "back-to-general");
    assert_eq!(back.database().len(), child.database().len());

    let out = evomotion(&[
        "snapshot",
        "restructure",
        "--from",
        path.to_str().unwrap(),
        "--structure",
        "clustered:3x2:3",
        "--out",
        dir.path().join("never.json").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("clustered:3x2:3"));
    assert!(!dir.path().join("never.json").exists());
}
