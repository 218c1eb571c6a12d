//! `evomotion robot init` and `--robot PROFILE` through the binary: what init proposes for the default
//! robot's URDF, what it refuses (each naming the field and writing nothing), and the commands that
//! take a profile agreeing with the ones that take `--urdf/--base/--tip`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_evomotion");

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `robot init` on a copy of the default robot's URDF with `extra` flags, writing into `dir`.
fn init(dir: &Path, extra: &[&str]) -> (Output, PathBuf) {
    let urdf = dir.join("arm.urdf");
    std::fs::copy(repo("robots/mahru_like_arm.urdf"), &urdf).expect("copy");
    let out = dir.join("arm.toml");
    let mut args = vec![
        "robot",
        "init",
        "--urdf",
        urdf.to_str().expect("utf-8"),
        "--base",
        "base_link",
        "--tip",
        "r_fingertip",
        "--weight-trials",
        "2",
        "--out",
        out.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    (run(&args), out)
}

#[test]
fn init_proposes_the_default_robots_own_arm_and_writes_a_profile_that_loads() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (out, path) = init(dir.path(), &["--hold", "waist_yaw=0"]);
    assert!(out.status.success(), "{}", text(&out));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(report["arm"]["shoulder"], "r_shoulder_link1");
    assert_eq!(report["arm"]["elbow"], "r_elbow_link");
    assert_eq!(report["arm"]["wrist"], "r_hand");
    assert_eq!(report["why"].as_array().map(Vec::len), Some(3), "{report}");
    // the people's shoulder at the robot's: every one of the 180 reaches reached, none named
    assert_eq!(
        report["placement"]["reached"], 180,
        "{}",
        report["placement"]
    );
    assert_eq!(report["placement"]["shoulder"], serde_json::Value::Null);
    assert_eq!(report["tracking"]["elbow"], 0.15);
    let written = evomotion::robot::RobotProfile::load(&path).expect("the profile loads");
    let default = evomotion::robot::RobotProfile::default_robot();
    assert_eq!(written.arm, default.arm);
    assert_eq!(written.hold, default.hold);
    assert_eq!(written.rest, default.rest);
    // the URDF is named relative to the profile
    assert!(
        std::fs::read_to_string(&path)
            .expect("read")
            .contains("urdf = \"arm.urdf\"")
    );
}

#[test]
fn init_refuses_bad_input_naming_it_and_writes_nothing() {
    let cases: [(&[&str], &[&str]); 4] = [
        (
            &["--hold", "l_knee=0"],
            &["--hold l_knee=0", "r_wrist_pitch"],
        ),
        (
            &[
                "--shoulder",
                "r_shoulder_link1",
                "--elbow",
                "l_forearm",
                "--wrist",
                "r_hand",
            ],
            &[
                "`arm.elbow`",
                "\"l_forearm\"",
                "base_link, torso, r_shoulder_link1",
            ],
        ),
        (
            &["--rest", "r_elbow_pitch=9"],
            &["r_elbow_pitch", "outside the joint's limits"],
        ),
        (&["--hold", "waist_yaw"], &["expected JOINT=VALUE"]),
    ];
    for (extra, words) in cases {
        let dir = tempfile::tempdir().expect("tempdir");
        let (out, path) = init(dir.path(), extra);
        assert!(!out.status.success(), "{extra:?} was accepted");
        let message = text(&out);
        for w in words {
            assert!(message.contains(w), "{extra:?}: {message}");
        }
        assert!(!path.exists(), "{extra:?} wrote {}", path.display());
    }
}

#[test]
fn a_chain_that_cannot_play_an_arm_is_refused_with_its_links() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("short.toml");
    let run = run(&[
        "robot",
        "init",
        "--urdf",
        repo("robots/mahru_like_arm.urdf").to_str().expect("utf-8"),
        "--base",
        "base_link",
        "--tip",
        "r_upper_arm",
        "--hold",
        "waist_yaw=0",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(!run.status.success());
    let message = text(&run);
    assert!(message.contains("cannot play a human arm"), "{message}");
    assert!(
        message.contains("base_link, torso, r_shoulder_link1, r_shoulder_link2, r_upper_arm"),
        "{message}"
    );
    assert!(!out.exists());
}

#[test]
fn fk_with_a_profile_is_fk_with_its_chain() {
    let dir = tempfile::tempdir().expect("tempdir");
    let states = dir.path().join("states.json");
    std::fs::write(
        &states,
        r#"{"states":[{"q":[0.1,-0.5,0.2,0.3,1.0,-0.4,0.6]}]}"#,
    )
    .expect("write");
    let states = states.to_str().expect("utf-8");
    let with_profile = run(&[
        "robot",
        "fk",
        "--robot",
        "robots/panda.toml",
        "--input",
        states,
    ]);
    let with_chain = run(&[
        "robot",
        "fk",
        "--urdf",
        "robots/panda/panda.urdf",
        "--base",
        "panda_link0",
        "--tip",
        "panda_hand_tcp",
        "--input",
        states,
    ]);
    assert!(with_profile.status.success(), "{}", text(&with_profile));
    assert!(with_chain.status.success(), "{}", text(&with_chain));
    assert_eq!(with_profile.stdout, with_chain.stdout);
}

#[test]
fn a_urdf_without_a_profile_is_pointed_at_robot_init() {
    let run = run(&[
        "demos",
        "show",
        "--urdf",
        "robots/panda/panda.urdf",
        "--base",
        "panda_link0",
        "--tip",
        "panda_hand_tcp",
        "--trial",
        "ADL001_forward_R_1",
    ]);
    assert!(!run.status.success());
    let message = text(&run);
    assert!(message.contains("evomotion robot init"), "{message}");
    assert!(message.contains("--robot"), "{message}");
}

#[test]
fn a_snapshot_of_another_robot_is_refused_by_quality_with_a_profile() {
    let run = run(&[
        "quality",
        "loso",
        "--robot",
        "robots/panda.toml",
        "--snapshot",
        "db_snapshots/human.json",
    ]);
    assert!(!run.status.success());
    let message = text(&run);
    assert!(
        message.contains("db_snapshots/human.json") && message.contains("robots/panda.toml"),
        "{message}"
    );
    assert!(message.contains("demos import --robot"), "{message}");
}

/// The `urdf = "…"` line's path, resolved against the profile's folder.
fn urdf_of(profile_text: &str, folder: &Path) -> PathBuf {
    let line = profile_text
        .lines()
        .find(|l| l.starts_with("urdf = "))
        .expect("a urdf line");
    let path = line["urdf = ".len()..].trim_matches('"');
    folder.join(path).canonicalize().expect("the urdf exists")
}

/// Each shipped public robot's profile is what the command in its `robots/NAME/SOURCE.md` writes:
/// the same text, but for the `urdf` line, which is relative to where the profile is written and
/// names the same file.
#[test]
fn each_shipped_profile_is_what_the_command_in_its_source_md_writes() {
    let dir = tempfile::tempdir().expect("tempdir");
    for name in ["panda", "ur5", "kuka_iiwa", "talos", "icub"] {
        let source =
            std::fs::read_to_string(repo(&format!("robots/{name}/SOURCE.md"))).expect("SOURCE.md");
        let section = source
            .split(&format!("## How `robots/{name}.toml` is made"))
            .nth(1)
            .unwrap_or_else(|| {
                panic!("{name}: SOURCE.md has no section on how its profile is made")
            });
        let block = section
            .split("```sh\n")
            .nth(1)
            .and_then(|b| b.split("```").next())
            .expect("a sh block");
        let words: Vec<&str> = block.split_whitespace().filter(|w| *w != "\\").collect();
        assert_eq!(
            &words[..3],
            ["evomotion", "robot", "init"],
            "{name}: {block}"
        );
        let out = dir.path().join(format!("{name}.toml"));
        let mut args: Vec<&str> = words[1..].to_vec();
        let at = args
            .iter()
            .position(|w| *w == "--out")
            .expect("the command writes with --out");
        assert_eq!(args[at + 1], format!("robots/{name}.toml"), "{name}");
        args[at + 1] = out.to_str().expect("utf-8");
        let run = run(&args);
        assert!(run.status.success(), "{name}: {}", text(&run));
        let made = std::fs::read_to_string(&out).expect("written");
        let shipped =
            std::fs::read_to_string(repo(&format!("robots/{name}.toml"))).expect("shipped");
        let body = |t: &str| -> Vec<String> {
            t.lines()
                .filter(|l| !l.starts_with("urdf = "))
                .map(str::to_owned)
                .collect()
        };
        assert_eq!(body(&made), body(&shipped), "{name}: the profile differs");
        assert_eq!(
            urdf_of(&made, dir.path()),
            urdf_of(&shipped, &repo("robots")),
            "{name}: another URDF"
        );
    }
}

/// `robot init --above-z 0` for an arm standing at its base: the placement it proposes keeps every
/// person's fingertip above the base plane (the UR5's own placement puts all 180 trials below
/// it), the retargeted reaches' robot fingertips too, and a bound no placement meets is refused
/// naming the lowest reached.
#[test]
fn init_above_z_keeps_the_people_s_reaches_above_the_base_plane() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ur5 = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "robot",
            "init",
            "--urdf",
            "robots/ur5/ur5.urdf",
            "--base",
            "base_link",
            "--tip",
            "tool0",
            "--rest",
            "shoulder_lift_joint=-1.5708",
            "--rest",
            "elbow_joint=1.5708",
            "--rest",
            "wrist_1_joint=-1.5708",
            "--rest",
            "wrist_2_joint=-1.5708",
            "--weight-trials",
            "2",
            "--out",
            out.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let report = |out: &Output| -> serde_json::Value {
        assert!(out.status.success(), "{}", text(out));
        serde_json::from_slice(&out.stdout).expect("json")
    };
    let free = report(&ur5(&[], &dir.path().join("free.toml")));
    assert!(free["placement"]["lowest_fingertip_z"].as_f64().unwrap() < 0.0);
    assert_eq!(free["placement"]["trials_below_base"], 180);
    let table = dir.path().join("table.toml");
    let above = report(&ur5(&["--above-z", "0"], &table));
    let lowest = above["placement"]["lowest_fingertip_z"].as_f64().unwrap();
    assert!(lowest >= 0.0, "{above}");
    assert_eq!(above["placement"]["trials_below_base"], 0);
    assert_eq!(above["placement"]["reached"], 180);
    // the robot's fingertip over every sample of the reaches retargeted with it
    let profile = evomotion::robot::RobotProfile::load(&table).expect("loads");
    let data = evomotion::demos::Dataset::load(&repo(evomotion::demos::DEFAULT_DATA_DIR))
        .expect("the shipped data");
    let mut retargeter = evomotion::demos::Retargeter::new(
        &profile.model,
        evomotion::demos::RetargetConfig::for_profile(&profile),
    )
    .expect("retargeter");
    let mut robot_data = profile.model.make_data();
    let trials: Vec<_> = data.trials_of(evomotion::demos::Arm::Right).collect();
    for trial in trials.iter().step_by(30) {
        let (motion, _) =
            evomotion::demos::retarget_trial(&data, trial, &mut retargeter).expect("retargets");
        for k in 0..motion.postures.nrows() {
            let q: Vec<f64> = motion.postures.row(k).iter().copied().collect();
            let tip =
                evomotion::robot::tip_position(&profile.model, &mut robot_data, &q).expect("fk");
            assert!(tip[2] > 0.0, "{}: sample {k} at z = {}", trial.name, tip[2]);
        }
    }
    // a bound no candidate meets
    let refused = ur5(&["--above-z", "5"], &dir.path().join("never.toml"));
    assert!(!refused.status.success());
    let message = text(&refused);
    assert!(message.contains("at or above z = 5 m"), "{message}");
    assert!(!dir.path().join("never.toml").exists());
}
