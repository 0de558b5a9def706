//! `homearm-planner --seed NAME`: one member of the planner pool. Loads the robot, the collision
//! shapes and the scene once, then waits; on every plan request it plans with its seed (or BiRRT
//! with `--seed birrt`) and publishes its result. The supervisor kills it when another member wins
//! and starts a fresh one. Until the perception service lands, the world comes from `--scene`.

use std::path::PathBuf;

use clap::Parser;
use homearm_ipc_types::Source;
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::plan::{PlanRequest, PlanResult};
use homearm_planner::PlannerSettings;
use homearm_planner::member::PoolMember;
use homearm_runtime::standby::Standby;
use homearm_runtime::{
    Control, ENV_SERVICE_NAME, IpcConfig, LoopMode, Runtime, ServiceResult, run_loop, service_exit,
};
use homearm_urdf::Robot;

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
    service_exit("homearm-planner", run(Args::parse()))
}

fn run(args: Args) -> ServiceResult {
    let dir = homearm_runtime::config_dir(args.config);
    let robot = Robot::from_settings(&dir.join("robot.toml"))?;
    let settings = PlannerSettings::load(&dir.join("planner.toml"))?;
    let scene_path = homearm_runtime::config_file(&dir, args.scene, "scenes/kitchen_table.toml");
    let scene = homearm_scene::Scene::load(&scene_path)?;
    // The same logic as `homearm replay --service planner-SEED` runs, warm before the first request.
    let mut member = PoolMember::new(robot, settings, scene, &args.seed, &homearm_urdf::cache_dir())?;
    let ipc = IpcConfig::from_env("homearm");
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| format!("planner-{}", args.seed));
    let mut rt = Runtime::new(&ipc, &name, Source::Planner, member.seed_index)?;
    let requests = rt.subscriber::<PlanRequest>(&rt.names.plan_request())?;
    let scenes = rt.subscriber::<SceneEstimate>(&rt.names.scene_estimate())?;
    let results = rt.publisher::<PlanResult>(&rt.names.plan_result())?;
    // A warm spare waits here, loaded and connected, until the supervisor needs it; it answers
    // the requests its dead predecessor may not have (the scenes it keeps all).
    match rt.await_promotion()? {
        Standby::Dismissed => return Ok(()),
        s => requests.skip_stamped_until(s.after_ns()),
    }
    // The supervisor's race judge learns from this which races make this member a loser.
    rt.announce_answers_planners(member.answers_mask())?;
    run_loop(&rt, &[&requests], None, LoopMode::WaitSet, |_| {
        let mut pending = Vec::new();
        requests.receive(|r| pending.push(*r))?;
        if pending.is_empty() {
            return Ok(Control::Continue);
        }
        // Every estimate since the last request, in order: a request names the one its goals
        // came from (replay feeds them the same way).
        scenes.receive(|e| member.observe_scene(e))?;
        for r in pending {
            match member.answer(&r, rt.clock.now_ns()) {
                // The header is the publisher's (sequence, source, stamp at send); the source
                // stamp is the request's.
                Ok(Some(answer)) => results.publish_copy(&rt.clock, &answer)?,
                Ok(None) => {}
                Err(e) => eprintln!("homearm-planner: request {}: {e}", r.request_id),
            }
        }
        Ok(Control::Continue)
    })?;
    Ok(())
}
