//! URDF loading rules of `RobotModel::from_urdf_*`: chain extraction, folding, payload, errors, and
//! that no input text makes the loader panic.

use evomotion::robot::{
    JointKind, RobotError, RobotModel, UrdfError, gravity_torques, rnea, rnea_derivative,
    tip_position,
};
use proptest::prelude::*;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/robots");

fn read(file: &str) -> String {
    std::fs::read_to_string(format!("{FIXTURES}/{file}")).unwrap()
}

/// A one-joint arm whose moving link is `body` (XML of links/joints below `l1`) .
fn one_joint(axis: &str, below: &str) -> String {
    format!(
        r#"<robot name="t"><link name="b"/>
        <joint name="j" type="revolute"><parent link="b"/><child link="l1"/>
          <origin xyz="0 0 0.1" rpy="0.2 0.1 0"/><axis xyz="{axis}"/>
          <limit lower="-2" upper="2" effort="0" velocity="0"/></joint>
        <link name="l1"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
          <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0.001" ixz="0" iyz="0"/></inertial></link>
        {below}</robot>"#
    )
}

#[test]
fn unknown_link_is_named_in_the_error() {
    let err = RobotModel::from_urdf_str(&read("mixed_chain.urdf"), "base", "hand").unwrap_err();
    assert!(matches!(&err, UrdfError::UnknownLink { link, .. } if link == "hand"));
    assert!(err.to_string().contains("unknown link `hand`"), "{err}");
}

#[test]
fn tip_not_below_base_is_no_path() {
    let xml = read("humanoid_upper.urdf");
    // upward (tip is the base's ancestor) and sideways (sibling branches)
    for (base, tip) in [("l_hand", "torso"), ("head", "l_hand")] {
        let err = RobotModel::from_urdf_str(&xml, base, tip).unwrap_err();
        assert!(matches!(err, UrdfError::NoPath { .. }), "{err}");
        assert!(err.to_string().contains("no path"));
    }
}

#[test]
fn chain_without_movable_joint_is_refused() {
    let err = RobotModel::from_urdf_str(&read("mixed_chain.urdf"), "l3", "l3_spacer").unwrap_err();
    assert!(matches!(err, UrdfError::EmptyChain { .. }), "{err}");
}

#[test]
fn floating_joint_on_the_chain_is_refused_by_name() {
    let xml = r#"<robot name="t"><link name="a"/><link name="b"/>
      <joint name="free" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#;
    let err = RobotModel::from_urdf_str(xml, "a", "b").unwrap_err();
    assert!(
        matches!(&err, UrdfError::UnsupportedJoint { joint, .. } if joint == "free"),
        "{err}"
    );
}

#[test]
fn zero_axis_and_malformed_xml_are_errors() {
    let err = RobotModel::from_urdf_str(&one_joint("0 0 0", ""), "b", "l1").unwrap_err();
    assert!(matches!(err, UrdfError::ZeroAxis { .. }), "{err}");
    let err = RobotModel::from_urdf_str("<robot name='x'><link name='a'>", "a", "a").unwrap_err();
    assert!(matches!(err, UrdfError::Parse { .. }), "{err}");
    let err = RobotModel::from_urdf_file(std::path::Path::new("/nonexistent/x.urdf"), "a", "b")
        .unwrap_err();
    assert!(matches!(err, UrdfError::Io { .. }), "{err}");
}

#[test]
fn visual_collision_and_material_content_is_not_validated() {
    // what urdfdom accepts and urdf-rs alone refused ("missing field `filename`"): example-robot-data's
    // iCub has a `<texture />` in every visual material; a mesh without a filename is as harmless
    let geometry = r#"<visual><geometry><mesh/></geometry>
          <material name="m"><texture /></material></visual>
        <collision><geometry><mesh/></geometry></collision>"#;
    let plain = one_joint("0 0 1", "");
    let decorated = plain
        .replace(
            "<link name=\"l1\">",
            &format!("<link name=\"l1\">{geometry}"),
        )
        .replace(
            "<robot name=\"t\">",
            "<robot name=\"t\"><material name=\"top\"><texture/></material>",
        );
    assert_ne!(plain, decorated);
    assert!(urdf_rs::read_from_string(&decorated).is_err());
    let a = RobotModel::from_urdf_str(&plain, "b", "l1").unwrap();
    let b = RobotModel::from_urdf_str(&decorated, "b", "l1").unwrap();
    let (mut da, mut db) = (a.make_data(), b.make_data());
    let ta = rnea(&a, &mut da, &[0.4], &[1.2], &[-0.7]).unwrap()[0];
    let tb = rnea(&b, &mut db, &[0.4], &[1.2], &[-0.7]).unwrap()[0];
    assert_eq!(ta, tb);
    assert!(ta.abs() > 1e-3);
}

#[test]
fn axis_length_does_not_matter() {
    let unit = RobotModel::from_urdf_str(&one_joint("0 0.6 0.8", ""), "b", "l1").unwrap();
    let long = RobotModel::from_urdf_str(&one_joint("0 3 4", ""), "b", "l1").unwrap();
    let (mut du, mut dl) = (unit.make_data(), long.make_data());
    let tu = rnea(&unit, &mut du, &[0.4], &[1.2], &[-0.7]).unwrap()[0];
    let tl = rnea(&long, &mut dl, &[0.4], &[1.2], &[-0.7]).unwrap()[0];
    assert!((tu - tl).abs() < 1e-14 && tu.abs() > 1e-3);
}

#[test]
fn links_behind_fixed_joints_and_beyond_the_tip_are_payload() {
    // l1 carries a 2 kg point-like link 0.3 m out behind a fixed joint, and a link beyond a held
    // revolute joint; merged by hand: 3 kg at x = (0.1·1 + 0.3·2)/3 with the parallel-axis inertia
    let payload = r#"<joint name="f" type="fixed"><parent link="l1"/><child link="lump"/>
        <origin xyz="0.3 0 0"/></joint>
      <link name="lump"><inertial><mass value="2"/>
        <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="held" type="revolute"><parent link="lump"/><child link="far"/><axis xyz="1 0 0"/>
        <origin xyz="0.1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <link name="far"/>"#;
    let folded = RobotModel::from_urdf_str(&one_joint("0 0 1", payload), "b", "l1").unwrap();
    let beyond = RobotModel::from_urdf_str(&one_joint("0 0 1", payload), "b", "lump").unwrap();
    let c: f64 = (0.1 + 0.6) / 3.0;
    let (d1, d2) = (0.1 - c, 0.3 - c);
    // about the merged COM: Iyy, Izz gain m·d² per part (offsets along x)
    let izz = 0.03 + 0.001 + 1.0 * d1 * d1 + 2.0 * d2 * d2;
    let iyy = 0.02 + 0.001 + 1.0 * d1 * d1 + 2.0 * d2 * d2;
    let merged = one_joint("0 0 1", "").replace(
        r#"<inertial><origin xyz="0.1 0 0"/><mass value="1"/>
          <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0.001" ixz="0" iyz="0"/></inertial>"#,
        &format!(
            r#"<inertial><origin xyz="{c} 0 0"/><mass value="3"/>
          <inertia ixx="0.011" iyy="{iyy}" izz="{izz}" ixy="0.001" ixz="0" iyz="0"/></inertial>"#
        ),
    );
    let merged = RobotModel::from_urdf_str(&merged, "b", "l1").unwrap();
    assert!((folded.total_moving_mass() - 3.0).abs() < 1e-14);
    for model in [&folded, &beyond] {
        let mut a = model.make_data();
        let mut b = merged.make_data();
        for (q, v, acc) in [(0.3, 0.0, 0.0), (-1.1, 2.0, 3.0), (1.7, -0.5, 0.2)] {
            let t1 = rnea(model, &mut a, &[q], &[v], &[acc]).unwrap()[0];
            let t2 = rnea(&merged, &mut b, &[q], &[v], &[acc]).unwrap()[0];
            assert!((t1 - t2).abs() < 1e-12 * (1.0 + t2.abs()), "{t1} vs {t2}");
        }
    }
}

#[test]
fn a_link_without_inertial_is_massless() {
    let empty = r#"<joint name="f" type="fixed"><parent link="l1"/><child link="e"/>
        <origin xyz="0.5 0 0"/></joint><link name="e"/>"#;
    let with = RobotModel::from_urdf_str(&one_joint("0 1 0", empty), "b", "e").unwrap();
    let without = RobotModel::from_urdf_str(&one_joint("0 1 0", ""), "b", "l1").unwrap();
    let (mut a, mut b) = (with.make_data(), without.make_data());
    let t1 = gravity_torques(&with, &mut a, &[0.4]).unwrap()[0];
    let t2 = gravity_torques(&without, &mut b, &[0.4]).unwrap()[0];
    assert_eq!(t1, t2);
    assert!(t1.abs() > 0.1);
}

#[test]
fn mimic_transmission_gazebo_and_middle_of_tree_chains_load() {
    let mixed = RobotModel::from_urdf_str(&read("mixed_chain.urdf"), "base", "tool").unwrap();
    assert_eq!(
        mixed.joint_names(),
        ["j_yaw", "j_tilt", "j_slide", "j_wrist", "j_roll"]
    );
    use JointKind::*;
    assert_eq!(
        mixed.joint_kinds(),
        [Continuous, Revolute, Prismatic, Revolute, Continuous]
    );
    assert_eq!(mixed.lower_limits()[0], f64::NEG_INFINITY);
    assert_eq!(mixed.upper_limits()[4], f64::INFINITY);
    assert_eq!(mixed.lower_limits()[2], -0.1);
    assert_eq!(mixed.velocity_limits()[0], f64::INFINITY);
    assert_eq!(mixed.effort_limits()[2], 200.0);
    // payload beyond the tip and the side branch ride on the last bodies
    assert!((mixed.body_masses()[3] - (0.6 + 0.25 + 0.1)).abs() < 1e-12);
    assert!((mixed.body_masses()[4] - (0.3 + 0.5)).abs() < 1e-12);
    let humanoid =
        RobotModel::from_urdf_str(&read("humanoid_upper.urdf"), "torso", "l_hand").unwrap();
    assert_eq!(humanoid.nv(), 4);
    assert!(
        humanoid
            .frame("head")
            .is_some_and(|f| humanoid.frame_body(f).is_none())
    );
    assert!(humanoid.frame("pelvis").is_none());
}

#[test]
fn algorithms_refuse_wrong_lengths_and_non_finite_inputs() {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let z = [0.0; 7];
    assert_eq!(
        rnea(&model, &mut data, &[0.0; 6], &z, &z).unwrap_err(),
        RobotError::Dimension {
            name: "q",
            expected: 7,
            got: 6
        }
    );
    let mut bad = z;
    bad[3] = f64::NAN;
    assert_eq!(
        rnea(&model, &mut data, &z, &bad, &z).unwrap_err(),
        RobotError::NonFinite {
            name: "v",
            index: 3
        }
    );
    assert!(matches!(
        rnea_derivative(&model, &mut data, &z, &z, &z, &z, &z, &[f64::INFINITY; 7]),
        Err(RobotError::NonFinite {
            name: "da",
            index: 0
        })
    ));
    assert!(tip_position(&model, &mut data, &[0.0; 8]).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
        let _ = RobotModel::from_urdf_str(&text, "base", "tool");
    }

    #[test]
    fn corrupted_urdf_never_panics(cut in 0usize..5492, len in 0usize..40, junk in "[<>/=\" a-z0-9.-]{0,8}") {
        let xml = read("mixed_chain.urdf");
        let cut = cut.min(xml.len());
        let end = (cut + len).min(xml.len());
        if xml.is_char_boundary(cut) && xml.is_char_boundary(end) {
            let text = format!("{}{}{}", &xml[..cut], junk, &xml[end..]);
            if let Ok(model) = RobotModel::from_urdf_str(&text, "base", "tool") {
                let mut data = model.make_data();
                let n = model.nv();
                let _ = rnea(&model, &mut data, &vec![0.1; n], &vec![0.2; n], &vec![0.3; n]);
            }
        }
    }
}

/// A revolute or prismatic joint on the chain without `<limit>` is refused naming it (URDF
/// requires the limits, and urdfdom refuses such a file), instead of being read as unlimited; a
/// continuous joint needs none, and a joint off the chain is not looked at.
#[test]
fn a_revolute_or_prismatic_chain_joint_without_a_limit_is_refused_naming_it() {
    let limit = r#"<limit lower="-2" upper="2" effort="0" velocity="0"/>"#;
    for kind in ["revolute", "prismatic"] {
        let urdf = one_joint("0 1 0", "")
            .replace(limit, "")
            .replace("revolute", kind);
        let err = RobotModel::from_urdf_str(&urdf, "b", "l1").unwrap_err();
        assert!(
            matches!(&err, UrdfError::MissingLimit { joint, kind: k } if joint == "j" && k == kind),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(
            message.contains("`j`")
                && message.contains("<limit>")
                && message.contains("continuous"),
            "{message}"
        );
    }
    let continuous = one_joint("0 1 0", "")
        .replace(limit, "")
        .replace("revolute", "continuous");
    let model = RobotModel::from_urdf_str(&continuous, "b", "l1").expect("continuous loads");
    assert_eq!(model.lower_limits()[0], f64::NEG_INFINITY);
    // a side branch's revolute joint without a limit is payload, not the chain's
    let side = r#"<joint name="side" type="revolute"><parent link="l1"/><child link="s"/>
        <axis xyz="0 0 1"/></joint><link name="s"/>"#;
    let model = RobotModel::from_urdf_str(&one_joint("0 1 0", side), "b", "l1").expect("loads");
    assert_eq!(model.upper_limits()[0], 2.0);
}
