//! Snapshot files: exact round trips, refusal of every kind of single-field corruption with a
//! message naming the field, atomic writes that never replace a good file with a refused one, and
//! a parser that never panics (proptest).

use crate::synthetic;

use std::sync::OnceLock;

use evomotion::database::StructureSpec;
use evomotion::snapshot::{Snapshot, SnapshotError, format};
use proptest::prelude::*;
use serde_json::Value;

/// One general and one clustered fixture, built once per test binary.
fn fixtures() -> &'static (Snapshot, Snapshot) {
    static FIXTURES: OnceLock<(Snapshot, Snapshot)> = OnceLock::new();
    FIXTURES.get_or_init(|| {
        (
            synthetic::snapshot(12, StructureSpec::General { k: 6 }),
            synthetic::snapshot(24, StructureSpec::TYPE1),
        )
    })
}

fn general() -> &'static Snapshot {
    &fixtures().0
}

fn clustered() -> &'static Snapshot {
    &fixtures().1
}

fn value_of(snapshot: &Snapshot) -> Value {
    serde_json::from_slice(&snapshot.to_json_bytes()).unwrap()
}

/// Loads a mutated file value, expecting a refusal; returns its message.
fn refused(value: &Value) -> (SnapshotError, String) {
    let bytes = serde_json::to_vec(value).unwrap();
    let err = Snapshot::from_json_bytes(&bytes).expect_err("a corrupted snapshot must be refused");
    // the message as printed: the refusal and its causes
    let message = evomotion::telemetry::error_chain(&err);
    (err, message)
}

/// As `refused`, after recomputing the checksum so that only the semantic check can catch it.
fn refused_resealed(value: &mut Value) -> (SnapshotError, String) {
    value["checksum"] = Value::String(format::checksum_of(value));
    refused(value)
}

fn assert_bitwise_equal(a: &Snapshot, b: &Snapshot) {
    assert_eq!(a.database().len(), b.database().len());
    for (p, q) in a
        .database()
        .primitives()
        .iter()
        .zip(b.database().primitives())
    {
        assert_eq!(p.id(), q.id());
        assert_eq!(
            p.condition().map(f64::to_bits),
            q.condition().map(f64::to_bits)
        );
        assert_eq!(
            p.trajectory().duration().to_bits(),
            q.trajectory().duration().to_bits()
        );
        assert_eq!(p.cost().to_bits(), q.cost().to_bits());
        assert_eq!(p.origin(), q.origin());
        let bits = |m: &nalgebra::DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(p.trajectory().samples()),
            bits(q.trajectory().samples())
        );
        assert_eq!(p.human().map(bits), q.human().map(bits));
    }
    assert_eq!(a.database().spec(), b.database().spec());
    assert_eq!(a.database().layout(), b.database().layout());
    assert_eq!(a.robot(), b.robot());
    assert_eq!(a.evolution(), b.evolution());
    assert_eq!(
        (&a.id(), &a.created_at(), &a.parent_id(), &a.description()),
        (&b.id(), &b.created_at(), &b.parent_id(), &b.description())
    );
}

#[test]
fn save_then_load_is_bitwise_exact_with_the_same_checksum() {
    let dir = tempfile::tempdir().unwrap();
    for snapshot in [general(), clustered()] {
        let path = dir
            .path()
            .join(format!("{}.json", snapshot.database().spec()));
        snapshot.save_atomic(&path).unwrap();
        let loaded = Snapshot::load(&path).unwrap();
        assert_bitwise_equal(snapshot, &loaded);
        assert_eq!(loaded.checksum(), snapshot.checksum());
        // parse → serialise is the identity on our files
        assert_eq!(loaded.to_json_bytes(), std::fs::read(&path).unwrap());
        assert_eq!(
            loaded.size_bytes(),
            std::fs::metadata(&path).unwrap().len() as usize
        );
    }
    // no temporary files are left behind
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn the_checksum_is_sha256_of_the_canonical_bytes() {
    let snapshot = general();
    let value = value_of(snapshot);
    assert_eq!(format::checksum_of(&value), snapshot.checksum());
    assert!(format::is_sha256_tag(snapshot.checksum()));
    // compact re-serialisation with other whitespace loads and has the same checksum
    let compact = serde_json::to_vec(&value).unwrap();
    assert_eq!(
        Snapshot::from_json_bytes(&compact).unwrap().checksum(),
        snapshot.checksum()
    );
}

#[test]
fn a_clustered_snapshot_keeps_its_cells_through_the_file() {
    let snapshot = clustered();
    assert_eq!(snapshot.database().spec(), &StructureSpec::TYPE1);
    let layout = snapshot.database().layout().unwrap();
    assert_eq!(layout.cells.len(), 6);
    assert!(layout.cells.iter().all(|c| c.len() <= 3));
    let value = value_of(snapshot);
    assert_eq!(value["structure"]["spec"], "clustered:3x2x1:3");
    assert_eq!(value["structure"]["cells"].as_array().unwrap().len(), 6);
    assert_eq!(
        value["primitives"].as_array().unwrap().len(),
        snapshot.database().len()
    );
}

#[test]
fn truncated_files_are_refused_as_json_errors_at_a_position() {
    let bytes = general().to_json_bytes();
    for cut in (0..bytes.len() - 2).step_by(bytes.len() / 97) {
        let err = Snapshot::from_json_bytes(&bytes[..cut]).expect_err("truncated file loaded");
        assert!(
            matches!(err, SnapshotError::Parse { .. }),
            "cut at {cut}: {err}"
        );
        assert!(err.to_string().contains("line"), "{err}");
    }
    let err = Snapshot::from_json_bytes(&bytes[..bytes.len() / 2])
        .unwrap_err()
        .to_string();
    assert!(err.contains("primitives["), "names where it stopped: {err}");
}

#[test]
fn a_changed_number_is_caught_by_the_checksum() {
    let mut value = value_of(general());
    let v = value["primitives"][3]["samples"][17][2].as_f64().unwrap();
    value["primitives"][3]["samples"][17][2] = serde_json::json!(v + 1e-6);
    let (err, message) = refused(&value);
    assert!(matches!(err, SnapshotError::Checksum { .. }), "{message}");
    assert!(message.contains("checksum"), "{message}");
    let mut value = value_of(general());
    value["description"] = "edited".into();
    assert!(matches!(refused(&value).0, SnapshotError::Checksum { .. }));
}

#[test]
fn wrong_shapes_are_refused_naming_the_array() {
    let mut value = value_of(general());
    value["primitives"][2]["samples"]
        .as_array_mut()
        .unwrap()
        .pop();
    let (_, message) = refused(&value);
    assert!(
        message.contains("primitives[2].samples") && message.contains("100 rows"),
        "{message}"
    );

    let mut value = value_of(general());
    value["primitives"][2]["samples"][5]
        .as_array_mut()
        .unwrap()
        .pop();
    let (_, message) = refused(&value);
    assert!(
        message.contains("primitives[2].samples[5]") && message.contains("6 values"),
        "{message}"
    );

    let mut value = value_of(general());
    value["primitives"][0]["condition"]
        .as_array_mut()
        .unwrap()
        .push(0.0.into());
    let (_, message) = refused(&value);
    assert!(message.contains("primitives[0].condition"), "{message}");

    let mut value = value_of(general());
    value["primitives"][1]["samples"][3][4] = "0.1".into();
    let (err, message) = refused(&value);
    assert!(matches!(err, SnapshotError::Field { .. }), "{message}");
    assert!(message.contains("primitives[1].samples[3][4]"), "{message}");

    let mut value = value_of(general());
    value["rest_posture"].as_array_mut().unwrap().pop();
    let (_, message) = refused(&value);
    assert!(message.contains("rest_posture"), "{message}");
}

#[test]
fn nan_and_out_of_range_numbers_are_refused_naming_the_field() {
    let mut value = value_of(general());
    value["primitives"][1]["duration"] = serde_json::json!(1234.5);
    let text = serde_json::to_string(&value).unwrap();
    assert_eq!(text.matches("1234.5").count(), 1);
    for bad in ["NaN", "1e999", "-1e999", "Infinity"] {
        let err = Snapshot::from_json_bytes(text.replace("1234.5", bad).as_bytes()).unwrap_err();
        assert!(matches!(err, SnapshotError::Parse { .. }), "{bad}: {err}");
        assert!(
            err.to_string().contains("primitives[1].duration"),
            "{bad}: {err}"
        );
    }
}

#[test]
fn a_changed_robot_is_refused_naming_what_changed() {
    let base = value_of(general());
    let urdf = base["robot"]["urdf"].as_str().unwrap().to_string();
    assert!(urdf.contains("effort=\"60\""));

    let mut value = base.clone();
    value["robot"]["urdf"] = urdf.replacen("effort=\"60\"", "effort=\"61\"", 1).into();
    let (err, message) = refused(&value);
    assert!(
        matches!(err, SnapshotError::RobotMismatch { .. }),
        "{message}"
    );
    assert!(
        message.contains("robot.effort[0]") && message.contains("61"),
        "{message}"
    );

    let mut value = base.clone();
    value["robot"]["urdf"] = urdf.replacen("<robot", "<robbot", 1).into();
    let (err, message) = refused(&value);
    assert!(matches!(err, SnapshotError::Robot { .. }), "{message}");
    assert!(message.starts_with("robot.urdf"), "{message}");

    let mut value = base.clone();
    value["robot"]["tip_link"] = "no_such_link".into();
    let (err, message) = refused(&value);
    assert!(matches!(err, SnapshotError::Robot { .. }), "{message}");
    assert!(message.contains("no_such_link"), "{message}");

    let mut value = base.clone();
    value["robot"]["joint_names"][1] = "elbow_renamed".into();
    let (_, message) = refused(&value);
    assert!(
        message.contains("robot.joint_names") && message.contains("elbow_renamed"),
        "{message}"
    );

    let mut value = base.clone();
    let upper = value["robot"]["upper"][2].as_f64().unwrap();
    value["robot"]["upper"][2] = serde_json::json!(upper + 0.1);
    let (_, message) = refused_resealed(&mut value);
    assert!(message.contains("robot.upper[2]"), "{message}");

    let mut value = base.clone();
    value["robot"]["name"] = "other_robot".into();
    let (_, message) = refused(&value);
    assert!(message.contains("robot.name"), "{message}");
}

#[test]
fn a_sample_outside_the_limits_is_refused_even_with_a_recomputed_checksum() {
    let snapshot = general();
    let mut value = value_of(snapshot);
    let upper = snapshot.robot().upper[3];
    value["primitives"][4]["samples"][50][3] = serde_json::json!(upper + 0.5);
    let (err, message) = refused_resealed(&mut value);
    assert!(matches!(err, SnapshotError::Field { .. }), "{message}");
    assert!(
        message.contains("primitives[4].samples[50][3]"),
        "{message}"
    );
    assert!(message.contains("outside the limits"), "{message}");
    // within the tolerance it loads
    let mut value = value_of(snapshot);
    value["primitives"][4]["samples"][50][3] = serde_json::json!(upper + 1e-10);
    value["checksum"] = Value::String(format::checksum_of(&value));
    let rest_fix = Snapshot::from_json_bytes(&serde_json::to_vec(&value).unwrap());
    // the rest posture is only row 0, so moving row 50 keeps it consistent
    rest_fix.unwrap();
    // a human sample is checked too
    let human_index = snapshot
        .database()
        .primitives()
        .iter()
        .position(|p| p.human().is_some())
        .unwrap();
    let mut value = value_of(snapshot);
    value["primitives"][human_index]["human"][10][0] = serde_json::json!(-10.0);
    let (_, message) = refused_resealed(&mut value);
    assert!(
        message.contains(&format!("primitives[{human_index}].human[10][0]")),
        "{message}"
    );
}

/// A kept hand motion (`hand`, the motion an offspring of the redundancy operator keeps the hand
/// of) reads back and re-serialises byte for byte, and is checked as the samples are: its
/// shape, and its samples within the limits, naming the field.
#[test]
fn a_kept_hand_motion_reads_back_and_is_checked_as_the_samples_are() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/hand_blend.json");
    let bytes = std::fs::read(&path).expect("the shipped hand_blend.json");
    let snapshot = Snapshot::from_json_bytes(&bytes).expect("loads");
    let index = snapshot
        .database()
        .primitives()
        .iter()
        .position(|p| p.hand().is_some())
        .expect("an offspring with a kept hand");
    assert!(
        snapshot.to_json_bytes() == bytes,
        "re-serialises byte for byte"
    );
    let p = &snapshot.database().primitives()[index];
    assert_eq!(p.hand_source().samples(), p.hand().unwrap());
    assert_ne!(p.hand(), p.human(), "the kept hand is not the real reach");
    // the summary (`snapshot inspect`, `GET /snapshots/{id}`) counts them
    let summary = snapshot.summary();
    let primitives = snapshot.database().primitives();
    assert_eq!(
        summary["primitives"]["with_hand_samples"],
        primitives.iter().filter(|p| p.hand().is_some()).count()
    );
    assert_eq!(
        summary["primitives"]["following_their_ancestors_hand"],
        primitives.len(),
        "every hand_blend.json primitive is an offspring that keeps a hand"
    );

    let base: Value = serde_json::from_slice(&bytes).unwrap();
    let mut value = base.clone();
    value["primitives"][index]["hand"][10][0] = serde_json::json!(-10.0);
    let (_, message) = refused_resealed(&mut value);
    assert!(
        message.contains(&format!("primitives[{index}].hand[10][0]")),
        "{message}"
    );
    let mut value = base;
    value["primitives"][index]["hand"]
        .as_array_mut()
        .unwrap()
        .pop();
    let (_, message) = refused_resealed(&mut value);
    assert!(
        message.contains(&format!("primitives[{index}].hand")),
        "{message}"
    );
}

#[test]
fn semantic_corruptions_with_recomputed_checksums_are_refused_naming_the_field() {
    let base = value_of(general());
    type Mutation = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(&str, Mutation)> = vec![
        (
            "primitives[0].duration",
            Box::new(|v| v["primitives"][0]["duration"] = 0.0.into()),
        ),
        (
            "primitives[5].id",
            Box::new(|v| v["primitives"][5]["id"] = v["primitives"][2]["id"].clone()),
        ),
        (
            "primitives[3].cost",
            Box::new(|v| v["primitives"][3]["cost"] = (-1.0).into()),
        ),
        (
            "rest_posture[0]",
            Box::new(|v| v["rest_posture"][0] = 0.123.into()),
        ),
        ("grid_samples", Box::new(|v| v["grid_samples"] = 100.into())),
        (
            "created_at",
            Box::new(|v| v["created_at"] = "yesterday".into()),
        ),
        ("id", Box::new(|v| v["id"] = "../escape".into())),
        (
            "structure.spec",
            Box::new(|v| v["structure"]["spec"] = "general:0".into()),
        ),
        (
            "structure.cells",
            Box::new(|v| v["structure"]["cells"] = serde_json::json!([[0]])),
        ),
        (
            "primitives[2].origin",
            Box::new(|v| v["primitives"][2]["origin"] = serde_json::json!({"kind": "alien"})),
        ),
        (
            "evolution.history[1].survivors",
            Box::new(|v| v["evolution"]["history"][1]["survivors"] = (-3).into()),
        ),
        ("extra", Box::new(|v| v["extra"] = 1.into())),
        (
            "primitives",
            Box::new(|v| v["primitives"] = serde_json::json!([])),
        ),
    ];
    for (name, mutate) in cases {
        let mut value = base.clone();
        mutate(&mut value);
        let (err, message) = refused_resealed(&mut value);
        assert!(
            matches!(err, SnapshotError::Field { .. }),
            "{name}: {message}"
        );
        assert!(message.starts_with(name), "{name}: {message}");
    }
}

#[test]
fn a_tampered_cluster_layout_is_refused() {
    let mut value = value_of(clustered());
    let cells = value["structure"]["cells"].as_array_mut().unwrap();
    let (from, to) = {
        let full = cells
            .iter()
            .position(|c| !c.as_array().unwrap().is_empty())
            .unwrap();
        let other = (full + 1) % cells.len();
        (full, other)
    };
    let moved = cells[from].as_array_mut().unwrap().pop().unwrap();
    cells[to] = serde_json::json!([moved]);
    let (_, message) = refused_resealed(&mut value);
    assert!(message.starts_with("structure"), "{message}");
    let mut value = value_of(clustered());
    value["structure"]["box_max"][0] = value["structure"]["box_min"][0].clone();
    let (_, message) = refused_resealed(&mut value);
    assert!(message.contains("axis 0"), "{message}");
    let mut value = value_of(clustered());
    value["structure"].as_object_mut().unwrap().remove("cells");
    let (_, message) = refused_resealed(&mut value);
    assert!(message.starts_with("structure.cells"), "{message}");
}

#[test]
fn versions_and_formats_this_build_does_not_read_are_refused() {
    let mut value = value_of(general());
    value["format_version"] = 3.into();
    let (err, message) = refused(&value);
    assert!(
        matches!(err, SnapshotError::UnsupportedVersion { .. }),
        "{message}"
    );
    assert!(
        message.contains("format_version 3") && message.contains("versions 1 to 2"),
        "{message}"
    );
    let mut value = value_of(general());
    value["format"] = "something-else".into();
    let (_, message) = refused(&value);
    assert!(message.starts_with("format"), "{message}");
    let mut value = value_of(general());
    value["checksum"] = "md5:abc".into();
    let (_, message) = refused(&value);
    assert!(message.starts_with("checksum"), "{message}");
    for text in ["[]", "null", "{}", "\"evomotion\"", ""] {
        assert!(
            Snapshot::from_json_bytes(text.as_bytes()).is_err(),
            "{text}"
        );
    }
    let trailing = [general().to_json_bytes(), b"{}".to_vec()].concat();
    assert!(matches!(
        Snapshot::from_json_bytes(&trailing),
        Err(SnapshotError::Parse { .. })
    ));
}

#[test]
fn a_refused_install_never_replaces_the_good_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("active.json");
    let good = general().to_json_bytes();
    std::fs::write(&path, &good).unwrap();
    let mut bad = good.clone();
    bad.truncate(bad.len() / 3);
    assert!(Snapshot::install(&bad, &path).is_err());
    let mut value = value_of(general());
    value["primitives"][0]["cost"] = 99.0.into();
    assert!(Snapshot::install(&serde_json::to_vec(&value).unwrap(), &path).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), good);
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no temporary files left"
    );
    // a good install replaces it
    let other = clustered().to_json_bytes();
    let installed = Snapshot::install(&other, &path).unwrap();
    assert_eq!(installed.checksum(), clustered().checksum());
    assert_eq!(std::fs::read(&path).unwrap(), other);
}

#[test]
fn a_failed_save_leaves_the_existing_file_and_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing-dir").join("s.json");
    let err = general().save_atomic(&path).unwrap_err();
    assert!(matches!(err, SnapshotError::Io { .. }), "{err}");
    assert!(err.to_string().contains("missing-dir"), "{err}");
    // renaming onto a directory fails after the temporary was written: it is cleaned up
    let target = dir.path().join("occupied");
    std::fs::create_dir(&target).unwrap();
    std::fs::write(target.join("keep"), b"x").unwrap();
    assert!(general().save_atomic(&target).is_err());
    assert_eq!(std::fs::read(target.join("keep")).unwrap(), b"x");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "only the directory remains"
    );
}

#[test]
fn derived_ids_come_from_the_content_and_parents_are_recorded() {
    let source = general();
    let db = source
        .database()
        .restructure(StructureSpec::General { k: 4 })
        .unwrap();
    let child = source.derive(None, "k=4".into(), db.clone(), None).unwrap();
    assert!(
        child.id().starts_with("snap-") && child.id().len() == 21,
        "{}",
        child.id()
    );
    assert_eq!(child.parent_id(), Some("fixture-1"));
    let reloaded = Snapshot::from_json_bytes(&child.to_json_bytes()).unwrap();
    assert_eq!(reloaded.id(), child.id());
    let stamped = child
        .clone()
        .with_created_at("2026-01-01T00:00:00Z")
        .unwrap();
    assert_ne!(stamped.checksum(), child.checksum());
    assert_eq!(
        Snapshot::from_json_bytes(&stamped.to_json_bytes())
            .unwrap()
            .created_at(),
        "2026-01-01T00:00:00Z"
    );
    assert!(
        source
            .derive(Some("bad id".into()), String::new(), db, None)
            .is_err()
    );
}

#[test]
fn summary_reports_robot_structure_primitives_sizes_and_history() {
    let snapshot = clustered();
    let summary = snapshot.summary();
    assert_eq!(summary["robot"]["joints"], 7);
    assert_eq!(summary["robot"]["tip_link"], "r_fingertip");
    assert_eq!(summary["structure"]["spec"], "clustered:3x2x1:3");
    assert_eq!(summary["structure"]["cells"].as_array().unwrap().len(), 6);
    assert_eq!(summary["primitives"]["count"], snapshot.database().len());
    assert_eq!(summary["sizes"]["bytes"], snapshot.to_json_bytes().len());
    assert_eq!(summary["history"].as_array().unwrap().len(), 2);
    let total = summary["primitives"]["total_cost"].as_f64().unwrap();
    assert!((total - snapshot.database().total_cost()).abs() < 1e-9 * total);
}

/// The committed version-1 file keeps loading and re-serialises byte for byte: a change of format
/// or of number printing (which the checksum depends on) fails here first. Regenerate it (only for
/// a deliberate format change) with `EVOMOTION_WRITE_FIXTURES=1 cargo test --test snapshot_files`.
#[test]
fn the_committed_v1_fixture_still_loads_byte_for_byte() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/snapshots/small_v1.json");
    if std::env::var_os("EVOMOTION_WRITE_FIXTURES").is_some() {
        synthetic::snapshot(3, StructureSpec::General { k: 3 })
            .with_created_at("2026-12-13T00:00:00Z")
            .unwrap()
            .save_atomic(&path)
            .unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();
    let snapshot = Snapshot::from_json_bytes(&bytes).unwrap();
    assert_eq!(snapshot.id(), "fixture-1");
    assert_eq!(snapshot.created_at(), "2026-12-13T00:00:00Z");
    assert_eq!(snapshot.database().len(), 3);
    assert_eq!(snapshot.to_json_bytes(), bytes);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn loading_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        prop_assert!(Snapshot::from_json_bytes(&bytes).is_err());
    }

    #[test]
    fn loading_json_shaped_noise_never_panics(text in r#"[\[\]{}",:0-9eE.+\- a-z]{0,256}"#) {
        let _ = Snapshot::from_json_bytes(text.as_bytes());
    }

    #[test]
    fn loading_mutated_valid_files_never_panics(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..6)
    ) {
        let mut bytes = general().to_json_bytes();
        for (at, byte, kind) in edits {
            let i = at.index(bytes.len());
            match kind {
                0 => bytes[i] = byte,
                1 => bytes.insert(i, byte),
                _ => { bytes.remove(i); }
            }
        }
        let _ = Snapshot::from_json_bytes(&bytes);
    }
}
