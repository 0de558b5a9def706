use homearm_grasp_ik::request::GoalChoice;
use homearm_planner::plan::Method;
use homearm_planner::termination::Termination;
use homearm_scene::Scene;
use homearm_supervisor::bench_plan::{scene_with_target, table2_grid};
use homearm_supervisor::plan_cli::{Loaded, Target, parse_start};
use std::path::Path;
use std::time::Duration;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seed = args.get(1).cloned().unwrap_or("wing".into());
    let start = args.get(2).cloned().unwrap_or("hang".into());
    let quick = args.get(3).map(|s| s != "full").unwrap_or(true);
    let cfg = Path::new("config");
    let loaded = Loaded::new(cfg).unwrap();
    let scene_file = cfg.join("scenes/table2.toml");
    let base = Scene::load(&scene_file).unwrap();
    let mut times = Vec::new();
    let mut iters = Vec::new();
    let mut ok = 0;
    for xy in table2_grid(quick) {
        let scene = scene_with_target(&base, xy).unwrap();
        let q0 = parse_start(&loaded.robot, "right_arm", &start).unwrap();
        let p = loaded
            .prepare(&scene, &scene_file, &q0, &Target::Object(1), GoalChoice::Natural)
            .unwrap();
        let m = if seed == "birrt" {
            Method::BiRrt
        } else {
            Method::TrajOpt { seed: seed.clone() }
        };
        let term = Termination::after(Duration::from_secs(10));
        let r = p.planner.plan(&p.start, &p.goals, &m, &term);
        if r.outcome == homearm_planner::Outcome::Success {
            ok += 1;
        }
        times.push(r.plan_ms);
        iters.push(r.iterations);
    }
    let mut s = times.clone();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut it = iters.clone();
    it.sort();
    println!(
        "{seed} {start}: ok {ok}/{} median {:.2} ms mean {:.2} iters median {} times {:?}",
        times.len(),
        s[s.len() / 2],
        s.iter().sum::<f64>() / s.len() as f64,
        it[it.len() / 2],
        times
            .iter()
            .map(|t| (t * 10.0).round() / 10.0)
            .collect::<Vec<_>>()
    );
}
