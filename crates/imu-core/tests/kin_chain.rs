//! Chain validation: every bad chain is rejected with an error that names the item and field.

use imu_core::chain::{
    ChainBuilder, ChainError, ChainSpec, ItemKind, JointDef, JointKind, JointMethod, MAX_LINKS,
    SegmentDef,
};
use imu_core::tracker::{Tracker, TrackerConfig};

const HINGE_X: JointKind = JointKind::Hinge {
    axis: Some([1.0, 0.0, 0.0]),
};

fn three() -> ChainBuilder {
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("a", "sa")).unwrap();
    b.add_segment(&SegmentDef::new("b", "sb")).unwrap();
    b.add_segment(&SegmentDef::new("c", "sc")).unwrap();
    b
}

/// The error of building [`three`] with `joints` (each of which is accepted on its own).
fn three_with(joints: &[JointDef<'_>]) -> ChainError {
    let mut b = three();
    for j in joints {
        b.add_joint(j).unwrap();
    }
    b.build().unwrap_err()
}

#[test]
fn good_chain_resolves_indices_and_order() {
    let mut b = three();
    // Joints added child-first: the order must still put parents first.
    b.add_joint(&JointDef::new("bc", "b", "c", JointKind::Spherical))
        .unwrap();
    b.add_joint(&JointDef::new("ab", "a", "b", HINGE_X).method(JointMethod::Thesis))
        .unwrap();
    let c = b.build().unwrap();
    assert_eq!(c.segment_count(), 3);
    assert_eq!(c.joint_count(), 2);
    assert_eq!(c.joint_order().collect::<Vec<_>>(), vec![1, 0]);
    assert_eq!(c.parent_joint(2), Some(0));
    assert_eq!(c.parent_joint(0), None);
    assert_eq!(c.sensor_index("sb"), Some(1));
    assert_eq!(c.joint_index("ab"), Some(1));
    assert_eq!(c.joint(1).unwrap().method, Some(JointMethod::Thesis));
}

#[test]
fn unknown_segment_names_the_joint_and_field() {
    let e = three_with(&[JointDef::new("elbow", "a", "forearm", HINGE_X)]);
    assert!(matches!(
        &e,
        ChainError::UnknownSegment {
            joint_index: 0,
            field: "child",
            ..
        }
    ));
    let msg = e.to_string();
    assert!(
        msg.contains("elbow") && msg.contains("forearm") && msg.contains("child"),
        "{msg}"
    );

    let e = three_with(&[JointDef::new("x", "nope", "b", HINGE_X)]);
    assert!(
        matches!(
            e,
            ChainError::UnknownSegment {
                field: "parent",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn cycles_are_rejected() {
    // a is root; b → c → b.
    let e = three_with(&[
        JointDef::new("bc", "b", "c", HINGE_X),
        JointDef::new("cb", "c", "b", HINGE_X),
    ]);
    assert!(matches!(e, ChainError::Cycle { .. }), "{e}");
    assert!(e.to_string().contains("cycle"), "{e}");

    let e = three_with(&[JointDef::new("self", "b", "b", HINGE_X)]);
    assert!(matches!(e, ChainError::Cycle { .. }), "{e}");
}

#[test]
fn two_parents_and_root_with_parent_are_rejected() {
    let e = three_with(&[
        JointDef::new("ac", "a", "c", HINGE_X),
        JointDef::new("bc", "b", "c", HINGE_X),
    ]);
    let ChainError::MultipleParents {
        segment,
        first_joint,
        second_joint,
    } = &e
    else {
        panic!("{e}")
    };
    assert_eq!(
        (
            segment.as_str(),
            first_joint.as_str(),
            second_joint.as_str()
        ),
        ("c", "ac", "bc")
    );

    let e = three_with(&[JointDef::new("ba", "b", "a", HINGE_X)]);
    assert!(matches!(e, ChainError::RootHasParent { .. }), "{e}");
}

#[test]
fn zero_axis_and_non_unit_quaternion_are_rejected() {
    let mut b = three();
    let e = b
        .add_joint(&JointDef::new(
            "j",
            "a",
            "b",
            JointKind::Hinge {
                axis: Some([0.0, 0.0, 0.0]),
            },
        ))
        .unwrap_err();
    assert!(matches!(e, ChainError::ZeroAxis { index: 0, .. }), "{e}");
    assert!(e.to_string().contains("axis"), "{e}");

    let e = b
        .add_joint(&JointDef::new(
            "j",
            "a",
            "b",
            JointKind::Hinge {
                axis: Some([f32::NAN, 1.0, 0.0]),
            },
        ))
        .unwrap_err();
    assert!(
        matches!(e, ChainError::BadNumber { field: "axis", .. }),
        "{e}"
    );

    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("a", "sa")).unwrap();
    let e = b
        .add_segment(&SegmentDef::new("b", "sb").mount([1.0, 0.1, 0.0, 0.0]))
        .unwrap_err();
    let ChainError::NonUnitQuaternion {
        index,
        segment,
        norm,
    } = &e
    else {
        panic!("{e}")
    };
    assert_eq!((*index, segment.as_str()), (1, "b"));
    assert!((norm - 1.004_987_6).abs() < 1e-5);
    // Slightly off unit (rounded TOML values) is accepted and normalised.
    b.add_segment(&SegmentDef::new("b", "sb").mount([0.6, 0.8001, 0.0, 0.0]))
        .unwrap();
    let e = b
        .add_segment(&SegmentDef::new("c", "sc").length_m(-0.1))
        .unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::BadNumber {
                field: "length",
                index: 2,
                ..
            }
        ),
        "{e}"
    );
    let e = b
        .add_segment(&SegmentDef::new("c", "sc").offset_m([0.0, f32::INFINITY, 0.0]))
        .unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::BadNumber {
                field: "offset",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn duplicates_and_bad_names_are_rejected() {
    let mut b = three();
    let e = b.add_segment(&SegmentDef::new("b", "sz")).unwrap_err();
    assert!(
        matches!(
            &e,
            ChainError::DuplicateName {
                item: ItemKind::Segment,
                field: "name",
                first: 1,
                second: 3,
                ..
            }
        ),
        "{e}"
    );
    let e = b.add_segment(&SegmentDef::new("z", "sa")).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::DuplicateName {
                field: "sensor",
                first: 0,
                ..
            }
        ),
        "{e}"
    );
    b.add_joint(&JointDef::new("j", "a", "b", HINGE_X)).unwrap();
    let e = b
        .add_joint(&JointDef::new("j", "b", "c", HINGE_X))
        .unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::DuplicateName {
                item: ItemKind::Joint,
                ..
            }
        ),
        "{e}"
    );
    let e = b.add_segment(&SegmentDef::new("", "s")).unwrap_err();
    assert!(
        matches!(e, ChainError::EmptyName { field: "name", .. }),
        "{e}"
    );
    let long = "x".repeat(40);
    let e = b.add_segment(&SegmentDef::new(&long, "s")).unwrap_err();
    assert!(matches!(e, ChainError::NameTooLong { len: 40, .. }), "{e}");
    let e = b
        .add_joint(&JointDef::new("k", "", "c", HINGE_X))
        .unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::EmptyName {
                field: "parent",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn too_many_links_and_no_segments_are_rejected() {
    assert!(matches!(
        ChainBuilder::new().build(),
        Err(ChainError::NoSegments)
    ));
    let names: Vec<String> = (0..=MAX_LINKS).map(|i| format!("s{i}")).collect();
    let mut b = ChainBuilder::new();
    for n in &names[..MAX_LINKS] {
        b.add_segment(&SegmentDef::new(n, n)).unwrap();
    }
    let e = b
        .add_segment(&SegmentDef::new(&names[MAX_LINKS], "x"))
        .unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::TooManyLinks {
                index: 32,
                max: 32,
                ..
            }
        ),
        "{e}"
    );
    // A full 32-link serial chain is fine.
    for k in 0..MAX_LINKS - 1 {
        let j = format!("j{k}");
        b.add_joint(&JointDef::new(
            &j,
            &names[k],
            &names[k + 1],
            JointKind::Spherical,
        ))
        .unwrap();
    }
    let c = b.build().unwrap();
    assert_eq!(c.joint_count(), 31);
    Tracker::new(&c, &TrackerConfig::default()).unwrap();
}

#[test]
fn independent_sensors_have_no_joints() {
    let c = ChainSpec::independent(&["imu", "imu2"]).unwrap();
    assert_eq!((c.segment_count(), c.joint_count()), (2, 0));
    assert!(c.is_root(0) && c.is_root(1));
    let e = ChainSpec::independent(&["imu", "imu"]).unwrap_err();
    assert!(matches!(e, ChainError::DuplicateName { .. }));
}

#[test]
fn unavailable_method_and_bad_config_are_errors() {
    let mut b = three();
    b.add_joint(
        &JointDef::new("ab", "a", "b", JointKind::Hinge { axis: None })
            .method(JointMethod::Constrained),
    )
    .unwrap();
    let c = b.build().unwrap();
    // The hinge constraint needs an axis.
    let e = Tracker::new(&c, &TrackerConfig::default()).unwrap_err();
    assert!(
        matches!(
            &e,
            ChainError::MethodUnavailable {
                method: "constrained",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("ab"));
    let c = three().build().unwrap();
    let cfg = TrackerConfig {
        max_gap_s: 0.0,
        ..TrackerConfig::default()
    };
    assert!(matches!(
        Tracker::new(&c, &cfg),
        Err(ChainError::InvalidConfig { field: "max_gap_s" })
    ));
}

#[test]
fn method_names_round_trip() {
    for m in [
        JointMethod::Thesis,
        JointMethod::Orientation,
        JointMethod::Constrained,
        JointMethod::Fused,
        JointMethod::Best,
    ] {
        assert_eq!(JointMethod::parse(m.as_str()), Some(m));
    }
    assert_eq!(JointMethod::parse("magic"), None);
}

#[test]
fn serial_chains_up_to_the_limit() {
    let c = ChainSpec::serial(32, JointKind::Spherical).unwrap();
    assert_eq!((c.segment_count(), c.joint_count()), (32, 31));
    assert_eq!(c.joint(30).unwrap().parent, 30);
    assert_eq!(c.sensor_index("s31"), Some(31));
    assert!(matches!(
        ChainSpec::serial(33, JointKind::Spherical),
        Err(ChainError::TooManyLinks { .. })
    ));
    assert_eq!(
        ChainSpec::serial(0, JointKind::Spherical),
        Err(ChainError::NoSegments)
    );
}
