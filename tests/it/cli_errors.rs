//! What the binary says when a command fails: one `error:` line that names each cause once, and
//! the error types under it, which say only their own layer and chain their cause.

use std::error::Error;
use std::path::Path;
use std::process::{Command, Output};

use evomotion::telemetry::error_chain;

fn evomotion(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(args)
        .env_remove(evomotion::config::AdminToken::ENV)
        .env_remove("EVOMOTION_STORE")
        .env_remove("EVOMOTION_SNAPSHOT")
        .env_remove("EVOMOTION_SNAPSHOT_DIR")
        .output()
        .expect("the evomotion binary runs")
}

/// `evomotion serve` on `dir` with the extra flags, which must refuse to start.
fn serve(dir: &Path, extra: &[&str]) -> Output {
    let dir = dir.to_str().expect("a UTF-8 temporary path");
    let mut args = vec![
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--log-format",
        "json",
        "--snapshot-dir",
        dir,
    ];
    args.extend_from_slice(extra);
    evomotion(&args)
}

/// The `error: …` line of a failed run (the last line of stderr).
fn error_line(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "the command must fail: {stderr}");
    let line = stderr.lines().last().unwrap_or_default().to_owned();
    assert!(line.starts_with("error: "), "{stderr}");
    line
}

/// Asserts that each of `causes` is said exactly once on `line`.
fn once(line: &str, causes: &[&str]) {
    for cause in causes {
        assert_eq!(line.matches(cause).count(), 1, "{cause:?} once in: {line}");
    }
}

#[test]
fn a_missing_robot_profile_is_said_once() {
    let line = error_line(&evomotion(&[
        "demos",
        "import",
        "--robot",
        "robots/nope.toml",
    ]));
    once(
        &line,
        &["robots/nope.toml", "No such file or directory (os error 2)"],
    );
}

#[test]
fn a_snapshot_dir_that_is_a_file_is_said_once() {
    let file = tempfile::NamedTempFile::new().unwrap();
    let line = error_line(&serve(file.path(), &[]));
    let name = file.path().to_str().unwrap();
    once(&line, &[name, "File exists (os error 17)", "creating"]);
}

#[test]
fn an_unknown_start_snapshot_id_is_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let line = error_line(&serve(dir.path(), &["--snapshot", "nope"]));
    once(&line, &["no snapshot with id `nope` in the store"]);
}

/// A layer of an error chain that also prints its cause: the chain says it twice.
#[derive(Debug)]
struct Embeds(std::io::Error);

impl std::fmt::Display for Embeds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "writing x: {}", self.0)
    }
}

impl Error for Embeds {
    fn source(&self) -> Option<&(dyn Error + 'static)> {
        Some(&self.0)
    }
}

#[test]
fn the_chain_does_not_repeat_a_cause_its_layer_already_ends_with() {
    let e = anyhow::Error::new(Embeds(std::io::Error::other("disk on fire"))).context("saving");
    assert_eq!(error_chain(&*e), "saving: writing x: disk on fire");
    // a shorter text that only happens to end the layer above is still printed
    let e = anyhow::anyhow!("no").context("say no");
    assert_eq!(error_chain(&*e), "say no: no");
}

/// Every error type of the service and the core that wraps a cause: its own message does not
/// contain the cause's, which the chain (how the binary, the logs and the problems print errors)
/// adds once.
#[test]
fn no_error_type_repeats_the_cause_it_chains() {
    use evomotion::database::DatabaseError;
    use evomotion::demos::DemosError;
    use evomotion::generate::GenerateError;
    use evomotion::jobs::JobError;
    use evomotion::motion::MotionError;
    use evomotion::report::ReportError;
    use evomotion::robot::{ProfileError, RobotError, UrdfError};
    use evomotion::snapshot::SnapshotError;
    use evomotion::snapshot::store::StoreError;

    let io = || std::io::Error::other("the disk said no");
    let urdf = || UrdfError::Io {
        path: "arm.urdf".into(),
        source: io(),
    };
    let snapshot_io = || SnapshotError::Io {
        action: "writing",
        path: "s.json".into(),
        source: io(),
    };
    let store_io = || StoreError::Io {
        action: "creating",
        path: "dir".into(),
        source: io(),
    };
    let job_io = || JobError::Io {
        action: "listing",
        path: "jobs".into(),
        source: io(),
    };
    let robot = || RobotError::Dimension {
        name: "q",
        expected: 7,
        got: 6,
    };
    let yaml = serde_yaml::from_str::<Vec<i32>>("[").unwrap_err();
    let json = serde_json::from_str::<Vec<i32>>("[").unwrap_err();
    let cancelled = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(async {
            let task = tokio::spawn(std::future::pending::<()>());
            task.abort();
            task.await.unwrap_err()
        });
    let errors: Vec<Box<dyn Error>> = vec![
        Box::new(urdf()),
        Box::new(snapshot_io()),
        Box::new(SnapshotError::Robot { source: urdf() }),
        Box::new(store_io()),
        Box::new(StoreError::from(snapshot_io())),
        Box::new(StoreError::Import {
            path: "s.json".into(),
            source: Box::new(StoreError::from(snapshot_io())),
        }),
        Box::new(ProfileError::Io {
            path: "robots/nope.toml".into(),
            source: io(),
        }),
        Box::new(ProfileError::Chain {
            path: "robots/arm.toml".into(),
            urdf: "arm.urdf".into(),
            base: "base".into(),
            tip: "tip".into(),
            source: Box::new(urdf()),
        }),
        Box::new(DemosError::Io {
            path: "trials.csv".into(),
            source: io(),
        }),
        Box::new(DemosError::Robot(robot())),
        Box::new(DemosError::Motion {
            id: "p1".into(),
            source: MotionError::NoJoints,
        }),
        Box::new(DemosError::Database(DatabaseError::Empty)),
        Box::new(job_io()),
        Box::new(JobError::Spawn { source: io() }),
        Box::new(ReportError::Generate {
            structure: "general:6".into(),
            target: [0.5, 0.1, 0.2],
            source: GenerateError::EmptySelection,
        }),
        Box::new(evomotion::http::StartupError::from(store_io())),
        Box::new(evomotion::http::StartupError::from(job_io())),
        Box::new(evomotion::http::StartupError::from(
            evomotion::fleet::FleetError::from(snapshot_io()),
        )),
        Box::new(evomotion::http::StartupError::from(
            evomotion::config::ConfigError::FleetWithoutToken,
        )),
        Box::new(evomotion::control::ControlError::from(cancelled)),
        Box::new(evomotion::http::StartupError::from(yaml)),
        Box::new(evomotion::http::StartupError::from(json)),
    ];
    for e in &errors {
        let mut layer: &dyn Error = e.as_ref();
        let mut layers = 0;
        while let Some(cause) = layer.source() {
            let (own, theirs) = (layer.to_string(), cause.to_string());
            assert!(
                !own.contains(&theirs),
                "{own:?} repeats its cause {theirs:?}"
            );
            layer = cause;
            layers += 1;
        }
        assert!(layers > 0, "{e:?} chains a cause");
        let chain = error_chain(e.as_ref());
        assert!(chain.matches("the disk said no").count() <= 1, "{chain}");
    }
}

/// `--snapshot` takes a stored id or a snapshot file's path (`evomotion serve --help`): a value
/// that is a path says what is wrong with the file.
#[test]
fn a_start_snapshot_path_says_the_file_is_missing_or_names_it_when_refused() {
    let dir = tempfile::tempdir().unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let missing = elsewhere.path().join("missing.json");
    let line = error_line(&serve(
        dir.path(),
        &["--snapshot", missing.to_str().unwrap()],
    ));
    assert!(
        line.contains(&format!(
            "the snapshot file {} does not exist",
            missing.display()
        )),
        "{line}"
    );
    assert!(!line.contains("no snapshot with id"), "{line}");

    let bad = elsewhere.path().join("bad.json");
    std::fs::write(&bad, "{ not json").unwrap();
    let line = error_line(&serve(dir.path(), &["--snapshot", bad.to_str().unwrap()]));
    assert!(
        line.contains(&format!(
            "importing the snapshot file {}: not valid JSON",
            bad.display()
        )),
        "{line}"
    );
}

/// A negative number after a flag is its value on every subcommand (`--duration -1` as
/// `--duration=-1`), so the command's own range check answers it, not clap's "unexpected argument".
#[test]
fn a_negative_number_is_a_flag_s_value_on_every_subcommand() {
    let line = error_line(&evomotion(&[
        "generate",
        "--target",
        "0.7,0.1,0",
        "--duration",
        "-1",
    ]));
    assert!(
        line.contains("duration -1 s is out of range: allowed 0.2 s to 10 s"),
        "{line}"
    );
    let line = error_line(&evomotion(&[
        "generate",
        "--target",
        "0.7,0.1,0",
        "--rate",
        "-5",
    ]));
    assert!(line.contains("rate_hz -5 is out of range"), "{line}");

    // the parser of the binary takes them on each subcommand with numeric flags
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path().to_str().unwrap();
    for args in [
        &[
            "evolve",
            "--from",
            "a.json",
            "--out",
            "b.json",
            "--tolerance",
            "-1",
        ][..],
        &[
            "evolve",
            "--from",
            "a.json",
            "--out",
            "b.json",
            "--polish-jerk",
            "-0.5",
        ],
        &[
            "demos",
            "import",
            "--cutoff-hz",
            "-6",
            "--acceleration-weight",
            "-1e-7",
        ],
        &[
            "structure",
            "search",
            "--from",
            "a",
            "--out",
            "b",
            "--table",
            "c",
            "--max-rms",
            "-1",
        ],
        &["quality", "loso", "--max-path-deviation-mm", "-2"],
        &[
            "serve",
            "--snapshot-dir",
            dir,
            "--job-nice",
            "-1",
            "--job-lease-secs",
            "-3",
        ],
        &[
            "generate",
            "--target",
            "-0.7,0.1,0",
            "--max-path-deviation-mm",
            "-1",
        ],
    ] {
        let parsed = evomotion::cli::Cli::try_parse_args_from(
            std::iter::once("evomotion").chain(args.iter().copied()),
        );
        if let Err(e) = parsed {
            assert!(
                !e.to_string().contains("unexpected argument"),
                "{args:?}: {e}"
            );
        }
    }
    // a float with an exponent, a list that starts with a negative number: clap sees no number
    let line = error_line(&evomotion(&[
        "demos",
        "import",
        "--acceleration-weight",
        "-1e-7",
    ]));
    assert!(
        line.contains("--acceleration-weight -0.0000001 must be 0 (off) or positive"),
        "{line}"
    );
    let e =
        evomotion::cli::Cli::try_parse_args_from(["evomotion", "report", "--sweep-bands", "-5,10"])
            .expect_err("a negative band");
    assert!(
        e.to_string()
            .contains("a band is a positive number of millimetres or `inf`, got \"-5\""),
        "{e}"
    );
    let line = String::from_utf8_lossy(
        &evomotion(&["serve", "--snapshot-dir", dir, "--job-nice", "-1"]).stderr,
    )
    .into_owned();
    assert!(
        line.contains("job nice value must be within 0..=19, got -1"),
        "{line}"
    );
    evomotion::cli::Cli::command_line().debug_assert();
}

/// `evomotion evolve --generations` is refused outside 1 to 1000 as `POST /evolve` refuses it,
/// before anything is read or written.
#[test]
fn evolve_refuses_the_generations_post_evolve_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.json");
    for (given, said) in [
        ("0", "generations must be 1 to 1000, got 0"),
        ("-1", "generations must be 1 to 1000, got -1"),
        ("1001", "generations must be 1 to 1000, got 1001"),
    ] {
        let output = evomotion(&[
            "evolve",
            "--from",
            "db_snapshots/human.json",
            "--out",
            out.to_str().unwrap(),
            "--generations",
            given,
        ]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(said), "{given}: {stderr}");
        assert!(!out.exists(), "nothing written for {given}");
    }
}

/// `evolve --hand-blend` with an operator whose offspring keep no hand, or outside 0 to 1, is
/// refused saying which, and writes nothing.
#[test]
fn evolve_refuses_a_hand_blend_with_another_operator_or_outside_0_to_1() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.json");
    for (operator, share, said) in [
        ("polish", "0.5", "goes with the `redundancy` operator"),
        ("line", "0.5", "not `line`"),
        ("redundancy", "1.5", "from 0 to 1, got 1.5"),
        ("redundancy", "-0.1", "got -0.1"),
        ("redundancy", "NaN", "got NaN"),
    ] {
        let output = evomotion(&[
            "evolve",
            "--from",
            "db_snapshots/default.json",
            "--operator",
            operator,
            "--hand-blend",
            share,
            "--out",
            out.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(
            output.status.code(),
            Some(1),
            "{operator} {share}: {stderr}"
        );
        assert!(
            stderr.contains("--hand-blend") && stderr.contains(said),
            "{operator} {share}: {stderr}"
        );
        assert!(!out.exists(), "nothing written for {operator} {share}");
    }
}

/// The polish operator's flags with another operator are refused, naming the flag, instead of
/// being ignored; nothing is written.
#[test]
fn evolve_refuses_a_polish_flag_with_another_operator() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.json");
    for (operator, flag, value) in [
        ("redundancy", "--polish-jerk", Some("1e-4")),
        ("line", "--polish-functions", Some("6")),
        ("redundancy", "--polish-after-line", None),
    ] {
        let mut args = vec![
            "evolve",
            "--from",
            "db_snapshots/human.json",
            "--operator",
            operator,
            "--out",
            out.to_str().unwrap(),
            flag,
        ];
        args.extend(value);
        let output = evomotion(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(1), "{operator} {flag}: {stderr}");
        assert!(
            stderr.contains(&format!("{flag} is a flag of --operator polish"))
                && stderr.contains(&format!("--operator {operator} does not use it")),
            "{stderr}"
        );
        assert!(!out.exists(), "nothing written for {operator} {flag}");
    }
}
