//! Table II poses that once defeated a planner, planned as `bench table2` plans them.

use homearm_cli::bench_plan::scene_with_target;
use homearm_cli::plan_cli::{Loaded, PlannerChoice, Target, parse_start, plan_in_process};
use homearm_grasp_ik::request::GoalChoice;
use homearm_planner::Outcome;
use homearm_scene::Scene;

/// Pose 197 (x 0.62, y 0.061: the right arm reaching across the body) puts the forearm 4 mm from
/// the torso at the goal, and every way there passes within about 1-2 cm of it. BiRRT, keeping
/// 15 mm from the robot's own links as from the world, timed out there at 10 s from both starts;
/// with the planners' one notion (the self margin, ramping from the goal's own) it plans it.
#[test]
fn birrt_reaches_across_the_body_from_both_starts() {
    let config = homearm_test_support::config_dir();
    let loaded = Loaded::new(&config).unwrap();
    let scene_file = config.join("scenes/table2.toml");
    let scene = scene_with_target(&Scene::load(&scene_file).unwrap(), [0.62, 0.061]).unwrap();
    for start in ["hang", "wing"] {
        let q0 = parse_start(&loaded.robot, "right_arm", start).unwrap();
        let p = loaded
            .prepare(&scene, &scene_file, &q0, &Target::Object(1), GoalChoice::Natural)
            .unwrap();
        assert!(!p.goals.is_empty(), "from {start}: {}", p.grasp_detail);
        // A generous deadline: the planner finds it or gives up, and no timing is judged here.
        let r = plan_in_process(&p, PlannerChoice::BiRrt, std::time::Duration::from_secs(10));
        assert_eq!(
            r.plan.outcome,
            Outcome::Success,
            "from {start}: {}",
            r.plan.detail
        );
        assert!(r.plan.checks.is_some_and(|c| c.valid), "from {start}");
    }
}
