//! IK solutions verified by FK on all three robots, distinct branches, bounded failure on an
//! unreachable pose, and Algorithm 1's order worked by hand.

use homearm_test_support::{repo, third_party_robot};

use homearm_grasp_ik::grasp::{GraspOptions, angle_diff, cylinder_grasps, heuristic_angles, theta_best};
use homearm_grasp_ik::ik::{IkOptions, IkSolver, pose_error, weighted_distance};
use homearm_urdf::{Chain, LoadOptions, Pose, Robot};
use nalgebra::Vector3;

fn check_chain(chain: Chain, n: usize) {
    let o = IkOptions::default();
    let mut s = IkSolver::new(chain.clone(), o);
    let mid: Vec<f64> = chain.limits.iter().map(|l| (l.lower + l.upper) / 2.0).collect();
    let mut solved = 0;
    for _ in 0..n {
        let target = chain.fk(&s.random_config());
        if let Some(q) = s.solve(&target, &mid) {
            solved += 1;
            let e = pose_error(&chain.fk(&q), &target);
            assert!(Vector3::new(e[0], e[1], e[2]).norm() <= o.position_tol + 1e-12);
            assert!(Vector3::new(e[3], e[4], e[5]).norm() <= o.orientation_tol + 1e-12);
            for (v, l) in q.iter().zip(&chain.limits) {
                assert!(*v >= l.lower && *v <= l.upper, "within limits");
            }
        }
    }
    assert!(solved >= n * 98 / 100, "{solved}/{n}");
}

#[test]
fn ik_solutions_check_out_by_fk_on_three_robots() {
    let ours = Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    check_chain(ours.group("right_arm").unwrap().clone(), 200);
    check_chain(ours.group("right_arm_with_torso").unwrap().clone(), 100);
    let panda = Robot::from_urdf(&third_party_robot("panda/panda.urdf"), &LoadOptions::default()).unwrap();
    check_chain(
        Chain::new(&panda.model, "panda_link0", "panda_link8").unwrap(),
        200,
    );
    let iiwa = Robot::from_urdf(
        &third_party_robot("kuka_iiwa/model.urdf"),
        &LoadOptions::default(),
    )
    .unwrap();
    check_chain(iiwa.group("arm").unwrap().clone(), 200);
}

#[test]
fn several_distinct_solutions_and_bounded_failure() {
    let ours = Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    let chain = ours.group("right_arm").unwrap().clone();
    let mut s = IkSolver::new(chain.clone(), IkOptions::default());
    let natural = ours.named_config("right_arm", "natural").unwrap().to_vec();
    let target = chain.fk(&natural);
    let sols = s.solve_many(&target, std::slice::from_ref(&natural), 8, 40, |_| true);
    assert!(sols.len() >= 2, "{} solutions", sols.len());
    for (i, a) in sols.iter().enumerate() {
        for b in &sols[i + 1..] {
            assert!(
                a.iter()
                    .zip(b)
                    .any(|(x, y)| (x - y).abs() > s.options.distinct_rad)
            );
        }
    }
    // The natural configuration itself is the nearest to natural.
    let w = ours.joint_weights("right_arm").unwrap();
    let best = sols
        .iter()
        .map(|q| weighted_distance(q, &natural, &w))
        .fold(f64::INFINITY, f64::min);
    assert!(best < 1e-3, "{best}");
    // Two metres away: no solution, after the bounded number of attempts.
    let far = Pose::translation(2.0, 0.0, 1.0) * target;
    assert!(s.solve(&far, &natural).is_none());
}

#[test]
fn algorithm_1_order_and_angles_worked_by_hand() {
    let o = GraspOptions::default();
    // 10 degree steps to 90: the best, then +10, -10, +20, -20, ..., +90, -90: 19 angles.
    let a = heuristic_angles(0.0, &o);
    assert_eq!(a.len(), 19);
    let deg: Vec<i64> = a.iter().map(|x| x.to_degrees().round() as i64).collect();
    assert_eq!(&deg[..5], &[0, 10, -10, 20, -20]);
    assert_eq!(&deg[17..], &[90, -90]);
    // Object straight ahead of joint 3: theta_best is the 30 degree wedge offset.
    let j3 = Vector3::new(0.0, -0.22, 1.04);
    let t = theta_best(&j3, &Vector3::new(0.6, -0.22, 0.74), &o);
    assert!((t.to_degrees() - 30.0).abs() < 1e-9);
    // Object 45 degrees to the left of joint 3: 75 degrees.
    let t = theta_best(&j3, &Vector3::new(0.5, 0.28, 0.74), &o);
    assert!((t.to_degrees() - 75.0).abs() < 1e-9);
    // The grasp poses approach horizontally at those angles, x up, at grasp height, backed off.
    let (best, g) = cylinder_grasps(&j3, &Vector3::new(0.6, -0.22, 0.74), 0.25, &o);
    let p = &g[0].base_from_tool;
    let z = p.rotation * Vector3::z();
    assert!((z.y.atan2(z.x) - best).abs() < 1e-12 && z.z.abs() < 1e-12);
    assert!(((p.rotation * Vector3::x()) - Vector3::z()).norm() < 1e-12);
    let h = (0.25 * o.grasp_height_fraction).min(o.max_grasp_height_m);
    assert_eq!(homearm_grasp_ik::grasp::grasp_height(0.25, &o), h);
    assert!((p.translation.z - (0.74 + h)).abs() < 1e-12);
    let back = Vector3::new(0.6, -0.22, 0.74 + h) - p.translation.vector;
    assert!((back.norm() - o.standoff_m).abs() < 1e-12);
    assert!(angle_diff(3.0 * std::f64::consts::PI, std::f64::consts::PI).abs() < 1e-12);
}
