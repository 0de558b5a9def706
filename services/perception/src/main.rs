//! `homearm-perception`: depth frames, detections and joint state in; a scene estimate and an
//! obstacle mesh out for every frame.

use std::path::PathBuf;

use clap::Parser;
use homearm_ipc_types::grasp::GraspRequest;
use homearm_ipc_types::perception::{ObstacleMesh, SceneEstimate};
use homearm_ipc_types::sim::{DepthFrame, Detections, JointState};
use homearm_ipc_types::{Payload, Source};
use homearm_perception::service::{CameraKinematics, Outputs, PerceptionService};
use homearm_perception::settings::PerceptionSettings;
use homearm_runtime::standby::Standby;
use homearm_runtime::{
    Control, ENV_SERVICE_NAME, IpcConfig, LoopMode, Publisher, Runtime, ServiceResult, run_loop, service_exit,
};

#[derive(Parser)]
#[command(name = "homearm-perception", about = "Depth perception service")]
struct Args {
    /// Configuration folder (robot.toml, perception.toml).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    service_exit("homearm-perception", run(Args::parse()))
}

/// Publishes one frame's outputs with the publishers' headers, keeping the source stamp.
fn send(
    rt: &Runtime,
    scenes: &Publisher<SceneEstimate>,
    meshes: &Publisher<ObstacleMesh>,
    o: &Outputs,
) -> Result<(), homearm_runtime::RuntimeError> {
    scenes.publish_copy(&rt.clock, &o.scene)?;
    meshes.publish_copy(&rt.clock, &o.mesh)
}

fn run(args: Args) -> ServiceResult {
    let dir = homearm_runtime::config_dir(args.config);
    let robot = homearm_urdf::Robot::from_settings(&dir.join("robot.toml"))?;
    let settings = PerceptionSettings::load(&dir.join("perception.toml"))?;
    let kinematics = CameraKinematics::new(robot.model, homearm_perception::CAMERA_LINK)?;
    let mut logic = PerceptionService::new(settings, kinematics);
    let ipc = IpcConfig::from_env("homearm");
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| "perception".into());
    let mut rt = Runtime::new(&ipc, &name, Source::Perception, 0)?;
    let depth = rt.subscriber::<DepthFrame>(&rt.names.depth_frame())?;
    let detections = rt.subscriber::<Detections>(&rt.names.detections())?;
    let joints = rt.subscriber::<JointState>(&rt.names.joint_state())?;
    let grasps = rt.subscriber::<GraspRequest>(&rt.names.grasp_request())?;
    let scenes = rt.publisher::<SceneEstimate>(&rt.names.scene_estimate())?;
    let meshes = rt.publisher::<ObstacleMesh>(&rt.names.obstacle_mesh())?;
    // A warm spare waits here, loaded and connected, until the supervisor needs it; it estimates
    // from the frames its dead predecessor may not have seen (the joint states and grasp
    // requests it keeps all: they are state).
    match rt.await_promotion()? {
        Standby::Dismissed => return Ok(()),
        s => {
            depth.skip_stamped_until(s.after_ns());
            detections.skip_stamped_until(s.after_ns());
        }
    }
    run_loop(
        &rt,
        &[&depth, &detections, &grasps],
        None,
        LoopMode::WaitSet,
        |_| {
            // The frames first, then the joint states and grasp requests, then the frames
            // processed: a request (or joint state) sent before a frame's capture applies to it
            // however long this process was preempted between the drains, as a replay of the
            // recorded traffic has it.
            let mut frames: Vec<(Box<DepthFrame>, bool)> = Vec::new();
            depth.receive_raw(|f, valid| {
                let mut copy = DepthFrame::boxed_zeroed();
                *copy = *f;
                frames.push((copy, valid));
            })?;
            joints.receive(|s| logic.on_joint_state(s))?;
            grasps.receive(|r| logic.on_grasp_request(r))?;
            let mut out = Vec::new();
            // Invalid frames are handed over too: the estimate says why they give nothing.
            for (f, valid) in &frames {
                out.extend(logic.on_depth(f, *valid, rt.clock.now_ns()));
            }
            detections.receive(|d| out.extend(logic.on_detections(d, rt.clock.now_ns())))?;
            for o in &out {
                send(&rt, &scenes, &meshes, o)?;
            }
            Ok(Control::Continue)
        },
    )?;
    Ok(())
}
