//! `evomotion demos ...` end to end through the binary, into temporary folders.

use std::path::PathBuf;
use std::process::Command;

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
