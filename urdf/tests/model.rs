//! Robot-model tests: FK against hand-computed poses, Jacobians against finite differences on all
//! three robots, the Panda's flange, named configurations, mimic joints, meshes, the ACM.

use homearm_test_support::{repo, third_party_robot};
use std::path::Path;

use approx::assert_relative_eq;
use homearm_urdf::acm::{AllowedReason, self_collisions};
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Chain, Geometry, LoadOptions, Robot, RobotModel};
use nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Position agreement of FK paths (exact arithmetic differs only by rounding).
const FK_TOL: f64 = 1e-12;
/// Agreement of an analytic Jacobian with central differences of step [`FD_STEP`].
const JAC_TOL: f64 = 1e-6;
const FD_STEP: f64 = 1e-6;

fn ours() -> Robot {
    Robot::from_settings(&repo().join("config/robot.toml")).expect("our robot loads")
}

fn panda() -> Robot {
    Robot::from_urdf(&third_party_robot("panda/panda.urdf"), &LoadOptions::default()).expect("panda loads")
}

fn iiwa() -> Robot {
    Robot::from_urdf(
        &third_party_robot("kuka_iiwa/model.urdf"),
        &LoadOptions::default(),
    )
    .expect("iiwa loads")
}

fn random_q(chain: &Chain, rng: &mut ChaCha8Rng) -> Vec<f64> {
    chain
        .limits
        .iter()
        .map(|l| rng.random_range(l.lower..=l.upper))
        .collect()
}

/// A planar RRP test chain whose poses are easy to compute by hand.
const TEST_CHAIN: &str = r#"<?xml version="1.0"?>
<robot name="rrp">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="l3"/>
  <link name="tool"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" effort="1" velocity="1"/>
  </joint>
  <joint name="fixed_tool" type="fixed">
    <parent link="l3"/><child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/>
  </joint>
</robot>"#;

#[test]
fn fk_matches_hand_computed_poses_of_a_small_chain() {
    let model =
        RobotModel::from_urdf_str(TEST_CHAIN, Path::new("rrp.urdf"), &LoadOptions::default()).unwrap();
    let chain = Chain::new(&model, "base", "tool").unwrap();
    assert_eq!(chain.joint_names, ["j1", "j2", "j3"]);
    let cases = [
        // (q, expected position, expected yaw of the tool)
        ([0.0, 0.0, 0.0], [1.5, 0.0, 0.6], std::f64::consts::FRAC_PI_2),
        (
            [std::f64::consts::FRAC_PI_2, 0.0, 0.2],
            [0.0, 1.7, 0.6],
            std::f64::consts::PI,
        ),
        (
            [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2, 0.1],
            [0.6, 1.0, 0.6],
            std::f64::consts::FRAC_PI_2,
        ),
    ];
    for (q, p, yaw) in cases {
        let pose = chain.fk(&q);
        assert_relative_eq!(pose.translation.vector, Vector3::from(p), epsilon = FK_TOL);
        let x = pose.rotation * Vector3::x();
        assert_relative_eq!(x, Vector3::new(yaw.cos(), yaw.sin(), 0.0), epsilon = FK_TOL);
        // The tree-wide FK agrees.
        let all = model.link_poses(&q);
        assert_relative_eq!(
            all[chain.tip].translation.vector,
            Vector3::from(p),
            epsilon = FK_TOL
        );
    }
}

fn check_jacobian(chain: &Chain, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let point = Vector3::new(0.01, -0.02, 0.03);
    let mut st = chain.state();
    for _ in 0..25 {
        let q = random_q(chain, &mut rng);
        chain.fk_jacobian(&q, &point, &mut st);
        let j = st.jacobian.clone();
        let pose0 = st.tip_pose;
        assert_relative_eq!(pose0, chain.fk(&q), epsilon = FK_TOL);
        for k in 0..chain.dof() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += FD_STEP;
            qm[k] -= FD_STEP;
            let (pp, pm) = (chain.fk(&qp), chain.fk(&qm));
            let lin = ((pp * nalgebra::Point3::from(point)) - (pm * nalgebra::Point3::from(point)))
                / (2.0 * FD_STEP);
            // Angular velocity from the rotation difference: R+ R-^T ~ I + [w] 2h.
            let dr = (pp.rotation * pm.rotation.inverse()).into_inner();
            let ang = Vector3::new(
                dr[(2, 1)] - dr[(1, 2)],
                dr[(0, 2)] - dr[(2, 0)],
                dr[(1, 0)] - dr[(0, 1)],
            ) / (4.0 * FD_STEP);
            let fd = Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z);
            let col: Vector6<f64> = j.column(k).into_owned();
            assert_relative_eq!(col, fd, epsilon = JAC_TOL, max_relative = JAC_TOL);
        }
    }
}

#[test]
fn jacobian_matches_finite_differences_on_all_three_robots() {
    let r = ours();
    for g in ["right_arm", "left_arm", "right_arm_with_torso", "neck"] {
        check_jacobian(r.group(g).unwrap(), 1);
    }
    check_jacobian(panda().group("arm").unwrap(), 2);
    check_jacobian(iiwa().group("arm").unwrap(), 3);
}

#[test]
fn chain_fk_agrees_with_tree_fk() {
    let r = ours();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let limits = r.model.variable_limits();
    for _ in 0..50 {
        let q: Vec<f64> = limits
            .iter()
            .map(|l| rng.random_range(l.lower..=l.upper))
            .collect();
        let all = r.model.link_poses(&q);
        for chain in r.groups.values() {
            let mut c = chain.clone();
            c.set_held(&r.model, &q);
            let tip = c.fk(&c.gather(&q));
            let expected = all[c.base].inverse() * all[c.tip];
            assert_relative_eq!(tip, expected, epsilon = 1e-10);
        }
    }
}

#[test]
fn panda_flange_at_zero_configuration() {
    let p = panda();
    assert_eq!(p.model.links[0].name, "panda_link0");
    let arm = p.group("arm").unwrap();
    assert_eq!(
        arm.joint_names,
        (1..=7).map(|i| format!("panda_joint{i}")).collect::<Vec<_>>()
    );
    let flange = Chain::new(&p.model, "panda_link0", "panda_link8").unwrap();
    let pose = flange.fk(&[0.0; 7]);
    // Franka's documented flange position at q = 0: a7 = 0.088 forward, d1 + d3 + d5 - d_F... up.
    assert_relative_eq!(
        pose.translation.vector,
        Vector3::new(0.088, 0.0, 0.926),
        epsilon = 1e-9
    );
    // The flange z axis points down at q = 0.
    assert_relative_eq!(pose.rotation * Vector3::z(), -Vector3::z(), epsilon = 1e-9);
    // Joint 4's upper limit in this file is 0.0 rad.
    assert_eq!(arm.limits[3].upper, 0.0);
}

#[test]
fn panda_mimic_finger_and_meshes() {
    let p = panda();
    let m = &p.model;
    let f2 = m.joint_index("panda_finger_joint2").unwrap();
    let f1 = m.joint_index("panda_finger_joint1").unwrap();
    let mimic = m.joints[f2].mimic.expect("finger 2 mimics finger 1");
    assert_eq!(mimic.leader, f1);
    assert_eq!(mimic.multiplier, 1.0);
    assert_eq!(m.dof(), 8, "7 arm joints and one finger variable");
    let mut q = vec![0.0; m.dof()];
    q[m.joints[f1].variable.unwrap()] = 0.03;
    assert_eq!(m.joint_value(f2, &q), 0.03);
    let poses = m.link_poses(&q);
    let left = poses[m.link_index("panda_leftfinger").unwrap()]
        .translation
        .vector;
    let right = poses[m.link_index("panda_rightfinger").unwrap()]
        .translation
        .vector;
    assert_relative_eq!((left - right).norm(), 0.06, epsilon = 1e-9);
    // OBJ collision meshes became convex hulls, one per mesh.
    let hulls = m
        .links
        .iter()
        .flat_map(|l| &l.collision)
        .filter(|c| matches!(c.geometry, Geometry::ConvexHull { .. }))
        .count();
    assert_eq!(hulls, 11, "link0..link7, hand, two fingers");
}

#[test]
fn iiwa_loads_relative_meshes() {
    let r = iiwa();
    let arm = r.group("arm").unwrap();
    assert_eq!(arm.dof(), 7);
    assert_eq!(r.model.links[arm.tip].name, "lbr_iiwa_link_7");
    assert!(r.model.links.iter().filter(|l| !l.collision.is_empty()).count() >= 8);
}

#[test]
fn our_robot_has_the_papers_layout_and_limits() {
    let r = ours();
    let m = &r.model;
    let arm = r.group("right_arm").unwrap();
    assert_eq!(arm.dof(), 7);
    let deg = |v: f64| v.to_degrees();
    let ranges: Vec<f64> = arm.limits.iter().map(|l| deg(l.upper - l.lower)).collect();
    for (got, want) in ranges.iter().zip([330.0, 190.0, 330.0, 170.0, 330.0, 60.0, 60.0]) {
        assert_relative_eq!(*got, want, epsilon = 1e-3);
    }
    let efforts: Vec<f64> = arm.limits.iter().map(|l| l.effort).collect();
    assert_eq!(&efforts[..5], &[46.32, 46.32, 33.33, 33.33, 9.04]);
    assert!(
        arm.limits
            .iter()
            .all(|l| (l.velocity - 120f64.to_radians()).abs() < 1e-4)
    );
    // Roll-Pitch-Roll-Pitch-Roll-Pitch-Yaw: at q = 0 the arm hangs along -z, so roll axes are
    // vertical and pitch/yaw axes horizontal.
    let axes: Vec<Vector3<f64>> = arm.joints.iter().map(|&j| m.axis_in_base_at_zero(j)).collect();
    for k in [2, 4] {
        assert!(axes[k].z.abs() > 0.999, "j{} is a roll about the arm", k + 1);
    }
    for k in [1, 3, 5, 6] {
        assert!(axes[k].z.abs() < 1e-9, "j{} is perpendicular to the arm", k + 1);
    }
    // The hand wedge: at q = 0 the approach axis leans 30 degrees from the forearm (-z), inward.
    let tool = arm.fk(&[0.0; 7]);
    let approach = tool.rotation * Vector3::z();
    assert_relative_eq!(
        approach.dot(&-Vector3::z()).acos().to_degrees(),
        30.0,
        epsilon = 1e-9
    );
    assert!(approach.y > 0.0, "the right palm faces the body (+y)");
    for f in [
        "right_palm_range_link",
        "right_bottom_range_link",
        "camera_optical_frame",
    ] {
        m.require_link(f).unwrap();
    }
}

#[test]
fn named_configurations_round_trip_and_are_sensible() {
    let r = ours();
    let text = std::fs::read_to_string(repo().join("config/robot.toml")).unwrap();
    let parsed: toml::Value = toml::from_str(&text).unwrap();
    let right = r.group("right_arm").unwrap();
    let left = r.group("left_arm").unwrap();
    let mut full = vec![0.0; r.model.dof()];
    let acm = AllowedCollisionMatrix::compute(&r.model, &AcmOptions::default());
    for name in ["hang", "wing", "natural"] {
        let q = r.named_config("right_arm", name).unwrap();
        let from_file: Vec<f64> = parsed["configs"]["right_arm"][name]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        assert_eq!(q, from_file.as_slice());
        // Well inside the limits: at least 0.1 rad from each.
        for (v, l) in q.iter().zip(&right.limits) {
            assert!(
                *v > l.lower + 0.1 && *v < l.upper - 0.1,
                "{name}: {v} near a limit"
            );
        }
        // The left arm's mirrored axes give the mirror-image pose.
        let pr = right.fk(q).translation.vector;
        let pl = left
            .fk(r.named_config("left_arm", name).unwrap())
            .translation
            .vector;
        assert_relative_eq!(pr, Vector3::new(pl.x, -pl.y, pl.z), epsilon = 1e-12);
        // Both arms in the configuration are free of self-collision.
        right.scatter(q, &mut full);
        left.scatter(q, &mut full);
        assert_eq!(
            self_collisions(&r.model, &acm, &full),
            Vec::<(String, String)>::new(),
            "{name}"
        );
    }
    const TABLE_TOP_Z: f64 = 0.74;
    assert!(
        right
            .fk(r.named_config("right_arm", "hang").unwrap())
            .translation
            .z
            < TABLE_TOP_Z - 0.2
    );
    assert!(
        right
            .fk(r.named_config("right_arm", "wing").unwrap())
            .translation
            .z
            > TABLE_TOP_Z + 0.1
    );
}

#[test]
fn acm_allows_adjacent_links_and_caches() {
    let r = ours();
    let opts = AcmOptions {
        samples: 500,
        seed: 3,
    };
    let dir = std::env::temp_dir().join(format!("homearm-acm-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let a = AllowedCollisionMatrix::load_or_compute(&r.model, &opts, &dir).unwrap();
    let b = AllowedCollisionMatrix::load_or_compute(&r.model, &opts, &dir).unwrap();
    assert_eq!(a, b, "the cached matrix reads back identically");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
    let m = &r.model;
    let idx = |n: &str| m.link_index(n).unwrap();
    assert!(a.is_allowed(idx("right_upper_arm_roll_link"), idx("right_elbow_link")));
    assert!(a.pairs.iter().any(|p| p.reason == AllowedReason::Adjacent));
    // The hand can hit the torso: that pair must stay checked.
    assert!(!a.is_allowed(idx("right_hand_link"), idx("torso_link")));
    // With the default sample count, rarer contacts are found too.
    let full = AllowedCollisionMatrix::compute(m, &AcmOptions::default());
    assert!(!full.is_allowed(idx("right_hand_link"), idx("left_hand_link")));
    assert!(!full.is_allowed(idx("right_forearm_link"), idx("base_link")));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn joint_weights_fall_from_shoulder_to_wrist() {
    let r = ours();
    let w = r.joint_weights("right_arm").unwrap();
    assert_eq!(w[0], 1.0);
    for k in 1..w.len() {
        assert!(w[k] <= w[k - 1] + 1e-12, "weights {w:?}");
    }
    assert!(w[6] >= 0.05);
}

#[test]
fn gravity_torques_match_the_virtual_work_of_the_potential_energy() {
    // tau_i = dV/dq_i with V = -sum m g . com: check against central differences.
    let r = ours();
    let m = &r.model;
    let g = Vector3::new(0.0, 0.0, -9.81);
    let potential = |q: &[f64]| -> f64 {
        let poses = m.link_poses(q);
        m.links
            .iter()
            .enumerate()
            .map(|(i, l)| -l.mass * g.dot(&(poses[i] * nalgebra::Point3::from(l.com)).coords))
            .sum()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let limits = m.variable_limits();
    for _ in 0..10 {
        let q: Vec<f64> = limits
            .iter()
            .map(|l| rng.random_range(l.lower..=l.upper))
            .collect();
        let tau = m.gravity_torques(&m.link_poses(&q), &g);
        for k in 0..m.dof() {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[k] += 1e-6;
            qm[k] -= 1e-6;
            let fd = (potential(&qp) - potential(&qm)) / 2e-6;
            assert!(
                (tau[k] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "joint {k}: {} vs {fd}",
                tau[k]
            );
        }
    }
    // Holding the arm straight out forward with nothing in the hand loads j1 with ~11 Nm.
    let arm = r.group("right_arm").unwrap();
    let mut q = vec![0.0; m.dof()];
    arm.scatter(
        &[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        &mut q,
    );
    let tau = m.gravity_torques(&m.link_poses(&q), &g);
    let j1 = m.joints[arm.joints[0]].variable.unwrap();
    assert!(tau[j1].abs() > 8.0 && tau[j1].abs() < 15.0, "{}", tau[j1]);
}

/// A held object as a link fixed to the tool: the model's old indices stay, forward kinematics
/// carries it with the tool, and the extended matrix keeps the old pairs and allows the given
/// ones; a duplicate name, an unknown parent and a matrix of another model are errors.
#[test]
fn a_fixed_link_moves_with_its_parent_and_extends_the_matrix() {
    use homearm_urdf::{CollisionShape, Pose};
    let robot = ours();
    let m = &robot.model;
    let tool = m.require_link("right_tool_link").unwrap();
    let offset = Pose::translation(0.0, 0.0, 0.05);
    let shape = CollisionShape::new(
        Pose::identity(),
        Geometry::Cylinder {
            radius: 0.03,
            half_length: 0.06,
        },
    )
    .unwrap();
    let held = m
        .with_fixed_link(tool, "held_object", offset, vec![shape.clone()], 0.4)
        .unwrap();
    assert_eq!(held.links.len(), m.links.len() + 1);
    assert_eq!(held.dof(), m.dof());
    let h = held.require_link("held_object").unwrap();
    assert_eq!(h, m.links.len());
    for (a, b) in m.links.iter().zip(&held.links) {
        assert_eq!(a.name, b.name);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let q: Vec<f64> = m.variable_limits().iter().map(|l| l.sample(&mut rng)).collect();
    let (old, new) = (m.link_poses(&q), held.link_poses(&q));
    for (a, b) in old.iter().zip(&new) {
        assert_relative_eq!(a.translation.vector, b.translation.vector, epsilon = FK_TOL);
    }
    let expected = old[tool] * offset;
    assert_relative_eq!(
        new[h].translation.vector,
        expected.translation.vector,
        epsilon = FK_TOL
    );
    assert!(
        m.with_fixed_link(tool, "right_tool_link", offset, vec![], 0.0)
            .is_err()
    );
    assert!(
        m.with_fixed_link(m.links.len(), "x", offset, vec![], 0.0)
            .is_err()
    );
    // Its mass loads the joints above it as a point load at its origin does.
    let g = Vector3::new(0.0, 0.0, -9.81);
    let extra = m.point_load_torques(&old, tool, &expected.translation.vector, &(g * 0.4));
    let (with, without) = (held.gravity_torques(&new, &g), m.gravity_torques(&old, &g));
    for v in 0..m.dof() {
        assert_relative_eq!(with[v] - without[v], extra[v], epsilon = 1e-9);
    }
    assert!(extra.iter().any(|t| t.abs() > 0.1), "the shoulder feels 0.4 kg");

    let acm = AllowedCollisionMatrix::compute(
        m,
        &AcmOptions {
            samples: 200,
            seed: 1,
        },
    );
    let finger = m.require_link("right_finger_a_distal_link").unwrap();
    let forearm = m.require_link("right_forearm_link").unwrap();
    let ext = acm.extended(&held, &[(h, finger)]).unwrap();
    for a in 0..m.links.len() {
        for b in 0..m.links.len() {
            assert_eq!(ext.is_allowed(a, b), acm.is_allowed(a, b));
        }
    }
    assert!(ext.is_allowed(h, finger) && ext.is_allowed(finger, h));
    assert!(!ext.is_allowed(h, forearm));
    assert!(ext.pairs.iter().any(|p| p.reason == AllowedReason::Holding));
    assert!(acm.extended(&panda().model, &[]).is_err(), "another robot");
    assert!(acm.extended(&held, &[(h, h + 1)]).is_err(), "no such link");
}
