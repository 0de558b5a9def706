//! `homearm-perception`: depth frames, detections and joint state in; a scene estimate and an
//! obstacle mesh out for every frame.

use std::path::PathBuf;

use clap::Parser;
use homearm_ipc_types::Source;
use homearm_ipc_types::grasp::GraspRequest;
use homearm_ipc_types::perception::{ObstacleMesh, SceneEstimate};
use homearm_ipc_types::sim::{DepthFrame, Detections, JointState};
use homearm_perception::service::{CameraKinematics, Outputs, PerceptionService};
use homearm_perception::settings::PerceptionSettings;
use homearm_runtime::{Control, ENV_SERVICE_NAME, IpcConfig, LoopMode, Publisher, Runtime, run_loop};

#[derive(Parser)]
#[command(name = "homearm-perception", about = "Depth perception service")]
struct Args {
    /// Configuration folder (robot.toml, perception.toml).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("homearm-perception: {e}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Publishes one frame's outputs with the publishers' headers, keeping the source stamp.
fn send(
    rt: &Runtime,
    scenes: &Publisher<SceneEstimate>,
    meshes: &Publisher<ObstacleMesh>,
    o: &Outputs,
) -> Result<(), homearm_runtime::RuntimeError> {
    scenes.publish(&rt.clock, o.scene.header.source_stamp_ns, |out| {
        let header = out.header;
        *out = *o.scene;
        out.header = header;
    })?;
    meshes.publish(&rt.clock, o.mesh.header.source_stamp_ns, |out| {
        let header = out.header;
        *out = *o.mesh;
        out.header = header;
    })
}

fn run(args: Args) -> Result<(), String> {
    let dir = homearm_runtime::config_dir(args.config);
    let robot = homearm_urdf::Robot::from_settings(&dir.join("robot.toml")).map_err(|e| e.to_string())?;
    let settings = PerceptionSettings::load(&dir.join("perception.toml")).map_err(|e| e.to_string())?;
    let kinematics = CameraKinematics::new(robot.model, homearm_perception::CAMERA_LINK)?;
    let mut logic = PerceptionService::new(settings, kinematics);
    let ipc = IpcConfig::from_env("homearm");
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| "perception".into());
    let rt = Runtime::new(&ipc, &name, Source::Perception, 0).map_err(|e| e.to_string())?;
    let depth = rt
        .subscriber::<DepthFrame>(&rt.names.depth_frame())
        .map_err(|e| e.to_string())?;
    let detections = rt
        .subscriber::<Detections>(&rt.names.detections())
        .map_err(|e| e.to_string())?;
    let joints = rt
        .subscriber::<JointState>(&rt.names.joint_state())
        .map_err(|e| e.to_string())?;
    let grasps = rt
        .subscriber::<GraspRequest>(&rt.names.grasp_request())
        .map_err(|e| e.to_string())?;
    let scenes = rt
        .publisher::<SceneEstimate>(&rt.names.scene_estimate())
        .map_err(|e| e.to_string())?;
    let meshes = rt
        .publisher::<ObstacleMesh>(&rt.names.obstacle_mesh())
        .map_err(|e| e.to_string())?;
    run_loop(
        &rt,
        &[&depth, &detections, &grasps],
        None,
        LoopMode::WaitSet,
        |_| {
            joints.receive(|s| logic.on_joint_state(s))?;
            grasps.receive(|r| logic.on_grasp_request(r))?;
            let mut out = Vec::new();
            // Invalid frames are handed over too: the estimate says why they give nothing.
            depth.receive_raw(|f, valid| out.extend(logic.on_depth(f, valid, rt.clock.now_ns())))?;
            detections.receive(|d| out.extend(logic.on_detections(d, rt.clock.now_ns())))?;
            for o in &out {
                send(&rt, &scenes, &meshes, o)?;
            }
            Ok(Control::Continue)
        },
    )
    .map_err(|e| e.to_string())?;
    Ok(())
}
