//! `homearm-grasp-ik`: answers grasp requests with ranked IK goals over iceoryx2. Objects come
//! from the latest usable scene estimate of perception (by track id), or from the scene file
//! given (`--scene`) until one arrives; the scene file's static geometry is used throughout.

use std::path::PathBuf;

use clap::Parser;
use homearm_grasp_ik::request::Grasper;
use homearm_ipc_types::Source;
use homearm_ipc_types::grasp::{GraspRequest, IkGoals};
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::sim::JointState;
use homearm_runtime::standby::Standby;
use homearm_runtime::{
    Control, ENV_SERVICE_NAME, IpcConfig, LoopMode, Runtime, ServiceResult, run_loop, service_exit,
};

#[derive(Parser)]
#[command(name = "homearm-grasp-ik", about = "Grasp heuristic and IK service")]
struct Args {
    /// Scene file of the static geometry, and of the objects until perception reports
    /// (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Configuration folder (robot.toml, scenes/).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    service_exit("homearm-grasp-ik", run(Args::parse()))
}

fn run(args: Args) -> ServiceResult {
    let dir = homearm_runtime::config_dir(args.config);
    let robot = homearm_urdf::Robot::from_settings(&dir.join("robot.toml"))?;
    let scene_path = homearm_runtime::config_file(&dir, args.scene, "scenes/kitchen_table.toml");
    let scene = homearm_scene::Scene::load(&scene_path)?;
    let options = homearm_grasp_ik::settings::load(&dir.join("grasp.toml"))?;
    let grasper = Grasper::new(robot, options, &homearm_urdf::cache_dir())?;
    // The same logic as `homearm replay --service grasp-ik` runs.
    let mut logic = homearm_grasp_ik::replay::GraspReplay::new(grasper, scene)?;
    let ipc = IpcConfig::from_env("homearm");
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| "grasp-ik".into());
    let mut rt = Runtime::new(&ipc, &name, Source::GraspIk, 0)?;
    let requests = rt.subscriber::<GraspRequest>(&rt.names.grasp_request())?;
    let states = rt.subscriber::<JointState>(&rt.names.joint_state())?;
    let scenes = rt.subscriber::<SceneEstimate>(&rt.names.scene_estimate())?;
    let goals = rt.publisher::<IkGoals>(&rt.names.ik_goals())?;
    // A warm spare waits here, loaded and connected, until the supervisor needs it; it answers
    // the requests its dead predecessor may not have.
    match rt.await_promotion()? {
        Standby::Dismissed => return Ok(()),
        s => requests.skip_stamped_until(s.after_ns()),
    }
    run_loop(&rt, &[&requests], None, LoopMode::WaitSet, |_| {
        let mut pending = Vec::new();
        requests.receive(|r| pending.push(*r))?;
        if pending.is_empty() {
            return Ok(Control::Continue);
        }
        // The robot as the latest joint state has it.
        if let Some(s) = states.latest()? {
            logic.observe(&s);
        }
        // The objects as perception saw them since the last request (a request names the
        // estimate it was made from; its subscriber buffer holds the last 64).
        scenes.receive(|e| logic.observe_scene(e))?;
        for r in pending {
            // The header is the publisher's (sequence, source, stamp at send); the source stamp
            // is the request's.
            goals.publish_copy(&rt.clock, &logic.answer(&r, rt.clock.now_ns()))?;
        }
        Ok(Control::Continue)
    })?;
    Ok(())
}
