//! Whole grasp requests on the shipped scenes: ranked, collision-free goals that reach their
//! grasp poses; and the failures (unknown object, not on a table, unreachable) as values.

use homearm_test_support::repo;

use homearm_grasp_ik::ik::pose_error;
use homearm_grasp_ik::request::{GoalChoice, GraspFailure, Grasper, RequestOptions, Side};
use homearm_scene::Scene;
use homearm_urdf::Robot;

/// The links `chain`'s joints move.
fn moved_links(m: &homearm_urdf::RobotModel, chain: &homearm_urdf::Chain) -> Vec<usize> {
    (0..m.links.len())
        .filter(|&l| chain.joints.iter().any(|&j| m.path_to_root(l).contains(&j)))
        .collect()
}

fn setup() -> (Grasper, Vec<f64>) {
    let robot = Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    let mut q = vec![0.0; robot.model.dof()];
    for arm in ["right_arm", "left_arm"] {
        robot
            .group(arm)
            .unwrap()
            .scatter(robot.named_config(arm, "hang").unwrap(), &mut q);
    }
    let cache = std::env::temp_dir().join(format!("homearm-grasp-test-{}", std::process::id()));
    (Grasper::new(robot, RequestOptions::default(), &cache).unwrap(), q)
}

#[test]
fn the_kitchen_bottle_gets_ranked_goals_that_reach_their_poses() {
    let (g, q) = setup();
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let a = g
        .request(&scene, 1, Side::Right, GoalChoice::Natural, &q)
        .unwrap();
    assert_eq!(a.candidates.len(), 19, "10 degree steps to 90 on both sides");
    let chain = g.robot.group("right_arm").unwrap();
    let mut n = 0;
    for c in &a.candidates {
        for w in c.goals.windows(2) {
            assert!(
                w[0].weighted_distance <= w[1].weighted_distance,
                "sorted by weighted distance"
            );
        }
        for goal in &c.goals {
            let e = pose_error(&chain.fk(&goal.q), &c.grasp.base_from_tool);
            assert!(e.norm() < 0.01, "reaches its grasp pose");
            n += 1;
        }
    }
    assert!(n >= 8, "{n} goals");
    let ranked = a.ranked_goals(8);
    assert_eq!(ranked.len(), 8);
    assert!(
        ranked
            .windows(2)
            .all(|w| w[0].1.weighted_distance <= w[1].1.weighted_distance)
    );
    // The left arm reaches the cup on the left.
    assert!(g.request(&scene, 4, Side::Left, GoalChoice::Natural, &q).is_ok());
    // Random choice keeps the same goals in another order.
    let r = g
        .request(&scene, 1, Side::Right, GoalChoice::Random(3), &q)
        .unwrap();
    let count =
        |a: &homearm_grasp_ik::request::Answer| a.candidates.iter().map(|c| c.goals.len()).sum::<usize>();
    assert_eq!(count(&r), count(&a));
}

#[test]
fn failures_are_values() {
    let (g, q) = setup();
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    assert_eq!(
        g.request(&scene, 99, Side::Right, GoalChoice::Natural, &q),
        Err(GraspFailure::UnknownObject(99))
    );
    // A bottle at the far end of a long table: beyond reach.
    let far = r#"
name = "far"
[[surface]]
name = "table"
kind = "table"
center = [1.5, 0.0]
size = [2.0, 1.0]
height = 0.74
[[object]]
id = 1
label = "bottle"
kind = "cylinder"
position = [2.3, 0.0]
radius = 0.035
height = 0.25
"#;
    let scene = Scene::parse(far, "far.toml").unwrap();
    assert_eq!(
        g.request(&scene, 1, Side::Right, GoalChoice::Natural, &q),
        Err(GraspFailure::NoIkSolution)
    );
}

#[test]
fn pose_targets_get_goals() {
    let (g, q) = setup();
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let natural = g.robot.named_config("right_arm", "wing").unwrap().to_vec();
    let pose = g.robot.group("right_arm").unwrap().fk(&natural);
    let a = g.request_pose(&scene, &pose, Side::Right, GoalChoice::Natural, &q);
    let a = a.unwrap_or_else(|e| panic!("{e}"));
    assert!(!a.candidates[0].goals.is_empty());
}

#[test]
fn grasp_settings_load_and_bad_values_are_named() {
    let o = homearm_grasp_ik::settings::load(&repo().join("config/grasp.toml")).unwrap();
    assert_eq!(o.grasp.step_deg, 10.0);
    assert!(o.require_approach);
    assert_eq!((o.tilted_approach_deg, o.tilted_approach_tries), (20.0, 2));
    let dir = std::env::temp_dir().join(format!("homearm-grasp-settings-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read_to_string(repo().join("config/grasp.toml")).unwrap();
    for (from, to, needle) in [
        ("step_deg = 10.0", "step_deg = 0.0", "heuristic.step_deg"),
        ("standoff_m = 0.06", "standoff_m = 6", "heuristic.standoff_m"),
        (
            "min_grasp_height_m = 0.038",
            "min_grasp_height_m = 0.5",
            "heuristic.min_grasp_height_m",
        ),
        ("[ik]", "[ik]\ncolour = 1", "colour"),
        (
            "require_approach = true",
            "require_approach = \"yes\"",
            "require_approach",
        ),
        (
            "tilted_approach_deg = 20.0",
            "tilted_approach_deg = 90.0",
            "service.tilted_approach_deg",
        ),
        (
            "tilted_approach_tries = 2",
            "tilted_approach_tries = 0",
            "service.tilted_approach_tries",
        ),
        (
            "tilted_approach_tries = 2",
            "tilted_approach_tries = 4",
            "at most 60",
        ),
    ] {
        let p = dir.join("grasp.toml");
        std::fs::write(&p, good.replace(from, to)).unwrap();
        let e = homearm_grasp_ik::settings::load(&p).unwrap_err();
        let e = e.to_string();
        assert!(e.contains("grasp.toml") && e.contains(needle), "{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A target cut by the sensor's minimum range (only its lower part seen) is grasped just below
/// the top of the part seen, not at the heuristic's share of that part (which can put the hand
/// into the table), and keeps its bottom; the 0.12 m cap still holds for a tall seen part.
#[test]
fn cut_targets_are_grasped_below_the_top_seen() {
    use homearm_grasp_ik::grasp::GraspOptions;
    use homearm_grasp_ik::replay::grasp_height_within_seen;
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let o = GraspOptions::default();
    let mut cup = scene.object(1).unwrap().clone();
    let bottom =
        |t: &homearm_scene::PlacedObject| t.base_from_object.translation.vector.z - t.dimensions[1] / 2.0;
    for (seen, grasp_at) in [(0.05, 0.04), (0.2, o.max_grasp_height_m)] {
        cup.dimensions[1] = seen;
        let t = grasp_height_within_seen(&cup, &o);
        assert!((bottom(&t) - bottom(&cup)).abs() < 1e-12);
        let h = homearm_grasp_ik::grasp::grasp_height(t.dimensions[1], &o);
        assert!((h - grasp_at).abs() < 1e-9, "seen {seen}: grasp at {h}");
        assert!(t.dimensions[1] >= seen);
    }
}

/// The grasp height: the heuristic's share, raised to the minimum for low objects (never above
/// 1 cm under the top), capped for tall ones.
#[test]
fn grasp_heights_clear_the_table_and_stay_on_the_object() {
    use homearm_grasp_ik::grasp::{GraspOptions, grasp_height};
    let o = GraspOptions::default();
    for (height, want) in [(0.25, 0.1125), (0.4, 0.12), (0.07, 0.038), (0.04, 0.03)] {
        assert!((grasp_height(height, &o) - want).abs() < 1e-12, "{height}");
    }
}

/// A box is approached toward an end face first, fingers across its narrow side: those side
/// grasps' approach is within 20 degrees of the long axis; then, when the long side fits the open
/// hand too, toward a long face (within 20 degrees of the short axis). The grasp centre of a box
/// deeper than the hand allows moves toward the hand; `box_face_toward` names the face each
/// grasp meets.
#[test]
fn box_side_grasps_approach_the_end_faces_first() {
    use homearm_grasp_ik::grasp::{GraspOptions, box_face_toward, box_grasp_depth, box_grasps, grasp_height};
    use nalgebra::Vector3;
    let o = GraspOptions::default();
    let j3 = Vector3::new(0.0, -0.25, 1.0);
    let bottom = Vector3::new(0.6, -0.2, 0.74);
    for (yaw_deg, size, long_faces) in [
        (0.0, [0.19, 0.07, 0.28], false),
        (90.0, [0.07, 0.19, 0.28], false),
        (20.0, [0.09, 0.06, 0.1], true),
        (-60.0, [0.07, 0.08, 0.07], true),
    ] {
        let yaw: f64 = f64::to_radians(yaw_deg);
        let (_, grasps) = box_grasps(&j3, &bottom, yaw, size, &o);
        let box_x = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        let box_y = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
        let (long, short) = if size[0] >= size[1] {
            (box_x, box_y)
        } else {
            (box_y, box_x)
        };
        let sides: Vec<_> = grasps
            .iter()
            .filter(|g| (g.base_from_tool.rotation * Vector3::z()).z.abs() < 1e-9)
            .collect();
        let skew = 20f64.to_radians().cos() - 1e-9;
        let toward_end = |z: &Vector3<f64>| z.dot(&long).abs() >= skew;
        let ends = sides
            .iter()
            .take_while(|g| toward_end(&(g.base_from_tool.rotation * Vector3::z())))
            .count();
        assert!(ends >= 3, "yaw {yaw_deg}: {ends} end-face grasps");
        assert_eq!(
            ends < sides.len(),
            long_faces,
            "yaw {yaw_deg}: {} side grasps",
            sides.len()
        );
        for (i, g) in sides.iter().enumerate() {
            let z = g.base_from_tool.rotation * Vector3::z();
            let normal = if i < ends { long } else { short };
            assert!(z.dot(&normal).abs() >= skew, "yaw {yaw_deg}: approach {z:?}");
            let (half, width) = box_face_toward(&z, &box_x, size);
            let want = if normal == box_x {
                (size[0] / 2.0, size[1])
            } else {
                (size[1] / 2.0, size[0])
            };
            assert_eq!((half, width), want, "yaw {yaw_deg}: the face met");
            let back = (half - box_grasp_depth(width).unwrap()).max(0.0);
            // The tool point, advanced by the standoff, lies on the face's normal `back` short of
            // the centre.
            let p = g.base_from_tool.translation.vector + z * o.standoff_m;
            let rel = p - bottom - Vector3::z() * grasp_height(size[2], &o);
            let along = rel.dot(&normal);
            assert!(
                (along.abs() - back).abs() < 1e-9 && (rel - normal * along).norm() < 1e-9,
                "yaw {yaw_deg}: {rel:?}"
            );
        }
    }
}

/// With the waist the arm reaches further: the kitchen can (0.66 m out, among the others) has
/// grasp poses whose final approach the right arm alone cannot follow; with the waist it has
/// more, with 8-value goals, the waist first and bent forward, each reaching its pose.
#[test]
fn the_waist_extends_the_reach() {
    let (mut g, q) = setup();
    g.options.require_approach = true;
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let reachable =
        |a: &homearm_grasp_ik::request::Answer| a.candidates.iter().filter(|c| !c.goals.is_empty()).count();
    let alone = g
        .request(&scene, 2, Side::Right, GoalChoice::Natural, &q)
        .map(|a| reachable(&a))
        .unwrap_or(0);
    let a = g
        .request_with(&scene, 2, Side::Right, true, GoalChoice::Natural, &q)
        .unwrap();
    assert!(
        reachable(&a) > alone,
        "{} with the waist, {alone} without",
        reachable(&a)
    );
    let chain = g.robot.group("right_arm_with_torso").unwrap();
    for c in &a.candidates {
        for goal in &c.goals {
            assert_eq!(goal.q.len(), 8);
            assert!(goal.q[0] > 0.0, "bent forward: {}", goal.q[0]);
            assert!(pose_error(&chain.fk(&goal.q), &c.grasp.base_from_tool).norm() < 0.01);
        }
    }
}

/// `box_grasp_depth` against the hand of the URDF: with the tool point that deep behind the end
/// face of a box that wide, no open finger (the sim's open closure, -0.5 rad) touches the box;
/// 1.5 cm deeper, one does where the width limits the depth; a box wider than the open hand
/// gets no depth, and no grasp request. The same for cylinders grasped on their axis.
#[test]
fn box_grasp_depth_fits_the_open_fingers() {
    use homearm_grasp_ik::grasp::{BOX_GRASP_DEPTH_M, box_grasp_depth, cylinder_fits_open_hand};
    use homearm_urdf::geometry::to_parry_pose;
    use nalgebra::Vector3;
    use parry3d_f64::query::intersection_test;
    let (g, mut q) = setup();
    let m = &g.robot.model;
    let finger = m.require_joint("right_finger_a_proximal_joint").unwrap();
    q[m.joints[finger].variable.unwrap()] = -0.5;
    let poses = m.link_poses(&q);
    let tool = poses[g.robot.group("right_arm").unwrap().tip];
    let approach = tool.rotation * Vector3::z();
    let link = |name: &str| m.require_link(name).unwrap();
    let base = |f: &str| {
        poses[link(&format!("right_finger_{f}_proximal_link"))]
            .translation
            .vector
    };
    // Across the fingers: from the thumb toward the two fingers, square to the approach.
    let mid = (base("a") + base("b")) / 2.0;
    let d = mid - base("thumb");
    let spread = (d - approach * d.dot(&approach)).normalize();
    let across = approach.cross(&spread);
    let fingers: Vec<usize> = ["a", "b", "thumb"]
        .iter()
        .flat_map(|f| ["proximal", "distal"].map(|s| link(&format!("right_finger_{f}_{s}_link"))))
        .collect();
    // The hand's frame with x across the fingers, y along the fingers' hinges, z the approach;
    // whether an open finger meets `shape` centred `ahead` of the tool point in that frame.
    let hand_axes = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        spread, across, approach,
    ]));
    let meets = |ahead: f64, shape: &dyn parry3d_f64::shape::Shape| {
        let centre = tool.translation.vector + approach * ahead;
        let pose = to_parry_pose(&homearm_urdf::Pose::from_parts(centre.into(), hand_axes));
        fingers.iter().any(|&l| {
            m.links[l].collision.iter().any(|c| {
                intersection_test(
                    &to_parry_pose(&(poses[l] * c.link_from_shape)),
                    c.parry.as_ref(),
                    &pose,
                    shape,
                )
                .unwrap()
                .intersecting
            })
        })
    };
    // A 0.19 m long, 0.3 m tall box `width` wide whose end face lies `depth` before the tool point.
    let touches = |width: f64, depth: f64| {
        let long = 0.19;
        let cuboid =
            parry3d_f64::shape::Cuboid::new(parry3d_f64::math::Vector::new(width / 2.0, 0.15, long / 2.0));
        meets(long / 2.0 - depth, &cuboid)
    };
    let mut last = f64::INFINITY;
    for width in [0.03, 0.05, 0.06, 0.07, 0.08, 0.09] {
        let depth = box_grasp_depth(width).unwrap_or_else(|| panic!("a {width} m box fits"));
        assert!(depth <= last, "narrower boxes allow at least as deep a grasp");
        last = depth;
        assert!(
            !touches(width, depth),
            "{width} m wide, {depth} m deep: a finger touches"
        );
        // The clearance kept (5 mm across) is about 9 mm of depth.
        if depth < BOX_GRASP_DEPTH_M {
            assert!(
                touches(width, depth + 0.015),
                "{width} m wide: the bound is not tight"
            );
        }
    }
    assert_eq!(box_grasp_depth(0.12), None);
    // Cylinders, the tool point on the axis: those that fit leave the open fingers free.
    let cylinder_touches = |radius: f64| meets(0.0, &parry3d_f64::shape::Cylinder::new(0.15, radius));
    for radius in [0.02, 0.035, 0.045] {
        assert!(cylinder_fits_open_hand(radius), "{radius}");
        assert!(
            !cylinder_touches(radius),
            "a {radius} m cylinder touches the open fingers"
        );
    }
    // A 0.049 m radius (a generated scene's jar) leaves less than the 5 mm clearance; 0.052 touches.
    assert!(!cylinder_fits_open_hand(0.049));
    assert!(cylinder_touches(0.052));
    // A box too wide for the hand is refused as a target, naming why.
    let mut scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let cereal = scene
        .objects
        .iter_mut()
        .find(|o| o.label == "cereal_box")
        .unwrap();
    cereal.dimensions[1] = 0.12;
    let id = cereal.id;
    match g.request(&scene, id, Side::Right, GoalChoice::Natural, &q) {
        Err(GraspFailure::InvalidTarget(why)) => assert!(why.contains("wider than the open hand"), "{why}"),
        other => panic!("{other:?}"),
    }
}

/// A cup 0.78 m out (generated scene 37) has no reachable grasp with the heuristic's horizontal
/// approach, even with the waist; with the service's tilted second try it has, every grasp pose
/// approaching tilted down by that much. (Scene 213's far cup, this test's first, has none now
/// that each approach step is checked: bending the waist further along it brings the hanging
/// left hand's fingers into the base.)
#[test]
fn a_far_low_cup_is_reached_with_the_approach_tilted() {
    let (mut g, q) = setup();
    let scene = homearm_scene::generate(37, 10).unwrap();
    let cup = scene
        .objects
        .iter()
        .find(|o| o.label == "cup" && o.base_from_object.translation.vector.x > 0.75)
        .expect("scene 37 has its far cup")
        .id;
    g.options.require_approach = true;
    let mut with_tilt = |tilt: f64| {
        g.options.tilted_approach_deg = tilt;
        g.request_with(&scene, cup, Side::Right, true, GoalChoice::Natural, &q)
    };
    assert_eq!(with_tilt(0.0).unwrap_err(), GraspFailure::NoIkSolution);
    let a = with_tilt(20.0).unwrap();
    assert!(a.candidates.iter().any(|c| !c.goals.is_empty()));
    for c in &a.candidates {
        let z = c.grasp.base_from_tool.rotation * nalgebra::Vector3::z();
        assert!((z.z + 20f64.to_radians().sin()).abs() < 1e-9, "approach {z:?}");
    }
}

/// The service's tilted tries go steeper one by one: the tea box 0.76 m out in generated scene
/// 63 has no goal with the approach tilted 20 degrees (either arm, with the waist), but has with
/// the second try's 40, every grasp pose approaching that steeply.
#[test]
fn a_second_tilted_try_goes_steeper() {
    let (mut g, q) = setup();
    let scene = homearm_scene::generate(63, 10).unwrap();
    let tea = scene.object(9).expect("scene 63 has object 9");
    assert_eq!(tea.label, "tea_box");
    assert!(tea.base_from_object.translation.vector.x > 0.75);
    g.options.require_approach = true;
    g.options.tilted_approach_deg = 20.0;
    let mut tries = |n: u32| {
        g.options.tilted_approach_tries = n;
        [Side::Right, Side::Left].map(|side| g.request_with(&scene, 9, side, true, GoalChoice::Natural, &q))
    };
    assert!(tries(1).iter().all(|a| a == &Err(GraspFailure::NoIkSolution)));
    let answers: Vec<_> = tries(2).into_iter().filter_map(Result::ok).collect();
    assert!(!answers.is_empty());
    for a in &answers {
        assert!(a.candidates.iter().any(|c| !c.goals.is_empty()));
        for c in &a.candidates {
            let z = c.grasp.base_from_tool.rotation * nalgebra::Vector3::z();
            // Side grasps tilt 40 degrees; the top grasp points straight down.
            assert!(
                (z.z + 40f64.to_radians().sin()).abs() < 1e-9 || (z.z + 1.0).abs() < 1e-9,
                "approach {z:?}"
            );
        }
    }
}

/// The open hand at every goal keeps clear of the target (the planners plan with it in their
/// world): every link the arm moves, fingers included, at least `TARGET_CLEARANCE_M` from it, on
/// generated scenes whose goals at the plain standoff did not always.
#[test]
fn every_goal_keeps_the_open_hand_clear_of_the_target() {
    use homearm_grasp_ik::collision::SceneCollider;
    use homearm_grasp_ik::request::TARGET_CLEARANCE_M;
    let (mut g, q) = setup();
    g.options.require_approach = true;
    let mut checked = 0;
    for seed in [101, 102, 103] {
        let scene = homearm_scene::generate(seed, 10).unwrap();
        for o in &scene.objects {
            let Ok(a) = g.request(&scene, o.id, Side::Right, GoalChoice::Natural, &q) else {
                continue;
            };
            let target = SceneCollider::object_only(&scene, o.id);
            let chain = g.robot.group("right_arm").unwrap();
            let m = &g.robot.model;
            let links = moved_links(m, chain);
            for goal in a.candidates.iter().flat_map(|c| &c.goals) {
                let mut full = q.clone();
                chain.scatter(&goal.q, &mut full);
                let poses = m.link_poses(&full);
                assert!(
                    target.clear_of(m, &poses, &links, TARGET_CLEARANCE_M - 1e-9),
                    "scene {seed} object {}: a goal's hand within {TARGET_CLEARANCE_M} m of it",
                    o.id
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 20, "{checked} goals checked");
}

/// Every goal's final approach (the tool advanced by the standoff along its axis in 1 cm IK
/// steps, as the pick's palm-servoed approach moves) keeps the arm off its own body (the
/// allowed-collision matrix applied) and off the scene but the target, on generated scenes
/// where picks faulted in the approach before each step was checked (the right shoulder link
/// into the upper arm's roll link).
#[test]
fn every_goal_approach_keeps_the_arm_off_itself_and_the_scene() {
    use homearm_grasp_ik::collision::{SceneCollider, hits_self};
    use homearm_grasp_ik::ik::{IkOptions, IkSolver};
    let (mut g, q) = setup();
    g.options.require_approach = true;
    let chain = g.robot.group("right_arm").unwrap().clone();
    let m = &g.robot.model;
    let links = moved_links(m, &chain);
    let standoff = g.options.grasp.standoff_m;
    let (mut checked, mut stepped) = (0, 0);
    for seed in [101, 102, 103, 115, 127, 137, 150] {
        let scene = homearm_scene::generate(seed, 10).unwrap();
        for o in &scene.objects {
            let Ok(a) = g.request(&scene, o.id, Side::Right, GoalChoice::Natural, &q) else {
                continue;
            };
            let others = SceneCollider::new(&scene, Some(o.id));
            for goal in a.candidates.iter().flat_map(|c| &c.goals) {
                let start = chain.fk(&goal.q);
                let axis = start.rotation * nalgebra::Vector3::z();
                let mut ik = IkSolver::new(chain.clone(), IkOptions::default());
                let mut here = goal.q.clone();
                for k in 1..=6 {
                    let mut target = start;
                    target.translation.vector += axis * (standoff * k as f64 / 6.0);
                    let Some(next) = ik.descend(&target, here.clone()) else {
                        break;
                    };
                    here = next;
                    let mut full = q.clone();
                    chain.scatter(&here, &mut full);
                    let poses = m.link_poses(&full);
                    assert!(
                        !hits_self(m, &g.acm, &poses, &links) && !others.hits_scene(m, &poses, &links),
                        "scene {seed} object {}: the approach hits the robot or the scene {:.3} m in",
                        o.id,
                        standoff * k as f64 / 6.0
                    );
                    stepped += 1;
                }
                checked += 1;
            }
        }
    }
    assert!(
        checked > 20 && stepped > 5 * checked,
        "{checked} goals, {stepped} steps checked"
    );
}

/// The kitchen bottle in the hand as grasped, lifted and carried over a free spot of the table:
/// the pose holding it upright 8 cm above the spot has goals, checked with the bottle as part of
/// the arm (the bottle's own estimate left out); a bottle 60 cm tall held that way does not fit
/// there (it would stand in the table).
#[test]
fn a_held_bottle_over_a_free_spot_gets_goals() {
    use homearm_ipc_types::Payload;
    use homearm_ipc_types::grasp::{GraspRequest, GraspStatus, IkGoals, TargetKind};
    use homearm_ipc_types::plan::HeldKind;
    use nalgebra::{UnitQuaternion, Vector3};
    let (g, q) = setup();
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let chain = g.robot.group("right_arm").unwrap();
    let a = g
        .request(&scene, 1, Side::Right, GoalChoice::Natural, &q)
        .unwrap();
    let (_, best) = a.ranked_goals(1)[0];
    let grasp = chain.fk(&best.q);
    let bottle = scene.objects.iter().find(|o| o.id == 1).unwrap();
    let bottom = bottle.base_from_object.translation.vector - Vector3::z() * bottle.dimensions[1] / 2.0;
    let bottom_in_tool = grasp.inverse() * nalgebra::Point3::from(bottom);
    let spot = Vector3::new(0.50, -0.08, 0.74);
    let above = spot + Vector3::z() * 0.08 - grasp.rotation * bottom_in_tool.coords;
    let mut r = GraspRequest::boxed_zeroed();
    r.request_id = 3;
    r.target_kind = TargetKind::Pose as u32;
    r.target_position = above.into();
    let rq = UnitQuaternion::from_rotation_matrix(&grasp.rotation);
    r.target_quat = [rq.i, rq.j, rq.k, rq.w];
    r.max_goals = 8;
    let object = grasp.inverse() * nalgebra::Point3::from(bottle.base_from_object.translation.vector);
    let turn = UnitQuaternion::from_rotation_matrix(
        &(grasp.rotation.inverse() * bottle.base_from_object.rotation.to_rotation_matrix()),
    );
    r.held.kind = HeldKind::Cylinder as u32;
    r.held.object_id = 1;
    r.held.dimensions = [bottle.dimensions[0], bottle.dimensions[1], 0.0];
    r.held.tip_from_object_position = object.coords.into();
    r.held.tip_from_object_quat = [turn.i, turn.j, turn.k, turn.w];
    assert!(r.validate().is_ok());
    // The robot as at the grasp: the bottle in the hand is where the scene has it.
    let mut q_grasp = q.clone();
    chain.scatter(&best.q, &mut q_grasp);
    let mut out = IkGoals::boxed_zeroed();
    homearm_grasp_ik::wire::answer(&g, &scene, &r, &q_grasp, &mut out);
    assert_eq!(out.status, GraspStatus::Ok as u32);
    assert!(out.n_goals > 0);
    let mut tall = r.clone();
    tall.held.dimensions[1] = 0.6;
    homearm_grasp_ik::wire::answer(&g, &scene, &tall, &q_grasp, &mut out);
    assert_eq!(out.status, GraspStatus::NoIkSolution as u32);
}
