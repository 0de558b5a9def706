//! SRDFs: the vendored Panda SRDF gives groups, named states and the declared allowed pairs;
//! bad SRDFs are refused naming the element.

use homearm_test_support::third_party_robot;
use homearm_urdf::acm::{AllowedReason, self_collisions};
use homearm_urdf::{LoadOptions, ModelError, Robot, Srdf};

fn panda() -> Robot {
    Robot::from_urdf(&third_party_robot("panda/panda.urdf"), &LoadOptions::default()).expect("panda loads")
}

#[test]
fn the_panda_srdf_gives_its_arm_group_default_state_and_pairs() {
    let mut robot = panda();
    let srdf = Srdf::load(&third_party_robot("panda/panda.srdf"), &robot.model).expect("srdf loads");
    robot.add_srdf(&srdf);
    let arm = robot.group("arm").expect("arm is a chain");
    assert_eq!(arm.dof(), 7);
    assert_eq!(arm.joint_names[0], "panda_joint1");
    assert_eq!(robot.model.links[arm.tip].name, "panda_link7");
    let q = robot.named_config("arm", "default").expect("default state");
    assert!((q[3] + 2.35619).abs() < 1e-9, "{q:?}");
    let e = robot.group("arm_and_hand").unwrap_err().to_string();
    assert!(e.contains("cannot be planned for"), "{e}");
    let acm = srdf.allowed_collisions(&robot.model);
    assert_eq!(acm.pairs.len(), 35);
    assert!(acm.pairs.iter().all(|p| p.reason == AllowedReason::Declared));
    let l0 = robot.model.link_index("panda_link0").unwrap();
    let l1 = robot.model.link_index("panda_link1").unwrap();
    let l5 = robot.model.link_index("panda_link5").unwrap();
    assert!(acm.is_allowed(l0, l1));
    assert!(!acm.is_allowed(l0, l5), "not declared: checked");
    // The default state is free of self-collision under the declared pairs.
    let mut qm = vec![0.0; robot.model.dof()];
    arm.scatter(q, &mut qm);
    assert_eq!(
        self_collisions(&robot.model, &acm, &qm),
        Vec::<(String, String)>::new()
    );
}

#[test]
fn bad_srdfs_are_refused_naming_the_element() {
    let robot = panda();
    let path = std::path::Path::new("bad.srdf");
    let cases = [
        ("<robot", "not a valid SRDF document"),
        (
            r#"<robot name="p"><disable_collisions link1="panda_link0" link2="nope" reason="Never"/></robot>"#,
            "no link 'nope'",
        ),
        (
            r#"<robot name="p"><group_state name="s" group="arm"><joint name="panda_joint1" value="x"/></group_state></robot>"#,
            "not a finite number",
        ),
        (
            r#"<robot name="p"><group_state name="s" group="arm"><joint name="j9" value="0"/></group_state></robot>"#,
            "no such joint",
        ),
    ];
    for (text, want) in cases {
        let e = Srdf::from_text(text, path, &robot.model).unwrap_err();
        assert!(matches!(
            e,
            ModelError::Parse { .. } | ModelError::Structure { .. } | ModelError::Value { .. }
        ));
        let m = e.to_string();
        assert!(m.contains("bad.srdf") && m.contains(want), "{m}");
    }
    // A group naming an unknown joint is kept as unplannable, with the reason.
    let s = Srdf::from_text(
        r#"<robot name="p"><group name="g"><joint name="j9"/></group></robot>"#,
        path,
        &robot.model,
    )
    .unwrap();
    assert!(s.unplannable["g"].contains("j9"), "{:?}", s.unplannable);
}
