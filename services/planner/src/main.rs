//! `homearm-planner --seed NAME`: one member of the planner pool. Loads the robot, the collision
//! shapes and the scene once, then waits; on every plan request it plans with its seed (or BiRRT
//! with `--seed birrt`) and publishes its result. The supervisor kills it when another member wins
//! and starts a fresh one. Until the perception service lands, the world comes from `--scene`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use homearm_collision::CollisionWorld;
use homearm_ipc_types::Source;
use homearm_ipc_types::command::Group;
use homearm_ipc_types::perception::NO_OBJECT;
use homearm_ipc_types::plan::{PlanRequest, PlanResult};
use homearm_planner::{Method, Planner, PlannerSettings, Termination, wire};
use homearm_runtime::{Control, ENV_SERVICE_NAME, IpcConfig, LoopMode, Runtime, run_loop};
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Robot};

#[derive(Parser)]
#[command(name = "homearm-planner", about = "One planner pool member")]
struct Args {
    /// A TrajOpt seed of config/planner.toml, or `birrt`.
    #[arg(long)]
    seed: String,
    /// Scene file of the collision world (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Configuration folder (robot.toml, planner.toml, scenes/).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("homearm-planner: {e}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    let dir = homearm_runtime::config_dir(args.config);
    let robot = Robot::from_settings(&dir.join("robot.toml")).map_err(|e| e.to_string())?;
    let settings = PlannerSettings::load(&dir.join("planner.toml")).map_err(|e| e.to_string())?;
    let scene_path = homearm_runtime::config_file(&dir, args.scene, "scenes/kitchen_table.toml");
    let scene = homearm_scene::Scene::load(&scene_path).map_err(|e| e.to_string())?;
    let method = if args.seed == "birrt" {
        Method::BiRrt
    } else if settings.seed(&args.seed).is_some() {
        Method::TrajOpt {
            seed: args.seed.clone(),
        }
    } else {
        let names: Vec<&str> = settings.seeds.iter().map(|s| s.name.as_str()).collect();
        return Err(format!(
            "--seed '{}': accepted birrt, {}",
            args.seed,
            names.join(", ")
        ));
    };
    let seed_index = settings
        .seeds
        .iter()
        .position(|s| s.name == args.seed)
        .unwrap_or(settings.seeds.len()) as u32;
    let acm = AllowedCollisionMatrix::load_or_compute(
        &robot.model,
        &AcmOptions::default(),
        &homearm_grasp_ik::cache_dir(),
    )
    .map_err(|e| e.to_string())?;
    let q_default = homearm_grasp_ik::replay::default_configuration(&robot)?;
    // Warm: the right arm's planner is built before the first request.
    let mut planners: BTreeMap<u32, Planner> = BTreeMap::new();
    let build = |group: Group, planners: &mut BTreeMap<u32, Planner>| -> Result<(), String> {
        if let std::collections::btree_map::Entry::Vacant(e) = planners.entry(group as u32) {
            e.insert(Planner::new(
                &robot,
                &acm,
                group.name(),
                CollisionWorld::from_scene(&scene, None),
                &q_default,
                settings.clone(),
            )?);
        }
        Ok(())
    };
    build(Group::RightArm, &mut planners)?;
    let ipc = IpcConfig::from_env("homearm");
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| format!("planner-{}", args.seed));
    let rt = Runtime::new(&ipc, &name, Source::Planner, seed_index).map_err(|e| e.to_string())?;
    let requests = rt
        .subscriber::<PlanRequest>(&rt.names.plan_request())
        .map_err(|e| e.to_string())?;
    let results = rt
        .publisher::<PlanResult>(&rt.names.plan_result())
        .map_err(|e| e.to_string())?;
    run_loop(&rt, &[&requests], None, LoopMode::WaitSet, |_| {
        let mut pending = Vec::new();
        requests.receive(|r| pending.push(*r))?;
        for r in pending {
            if !wire::answers(&method, r.planner) {
                continue;
            }
            let group = Group::from_code(r.group).unwrap_or(Group::RightArm);
            let term = Termination::after(Duration::from_nanos(r.deadline_ns.max(1)));
            let plan = match build(group, &mut planners) {
                Err(e) => {
                    eprintln!(
                        "homearm-planner: request {}: group {}: {e}",
                        r.request_id,
                        group.name()
                    );
                    continue;
                }
                Ok(()) => {
                    let p = planners.get_mut(&(group as u32)).expect("built");
                    let exclude = (r.target_object_id != NO_OBJECT).then_some(r.target_object_id);
                    if let Err(e) = p.set_world(CollisionWorld::from_scene(&scene, exclude)) {
                        eprintln!("homearm-planner: request {}: {e}", r.request_id);
                        continue;
                    }
                    let (start, goals) = wire::request_states(&r);
                    let mut q_base = q_default.clone();
                    if start.len() == p.checker.chain.dof() {
                        p.checker.chain.scatter(&start, &mut q_base);
                    }
                    p.set_base(&q_base);
                    p.plan(&start, &goals, &method, &term)
                }
            };
            results.publish(&rt.clock, r.header.stamp_ns, |out| {
                wire::fill_result(&plan, r.request_id, seed_index, out);
            })?;
        }
        Ok(Control::Continue)
    })
    .map_err(|e| e.to_string())?;
    Ok(())
}
