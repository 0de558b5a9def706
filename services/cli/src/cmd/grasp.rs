//! `homearm grasp`.

use super::*;

#[derive(Args)]
pub struct Grasp {
    /// Scene (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Object id in the scene.
    #[arg(long)]
    object: u32,
    /// right or left.
    #[arg(long, default_value = "right")]
    arm: String,
    /// Order goals randomly (seeded) instead of by distance to the natural configuration.
    #[arg(long)]
    random_seed: Option<u64>,
    #[arg(long)]
    json: bool,
}

impl Grasp {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            scene,
            object,
            arm,
            random_seed,
            json,
        } = self;
        let side = match arm.as_str() {
            "right" => homearm_grasp_ik::request::Side::Right,
            "left" => homearm_grasp_ik::request::Side::Left,
            other => return Err(InputError(format!("--arm '{other}': accepted right, left")).into()),
        };
        let dir = robot_cli::config_dir(cfg);
        let scene = scene.unwrap_or_else(|| dir.join("scenes/kitchen_table.toml"));
        let report = homearm_cli::grasp_cli::grasp(&dir, &scene, object, side, random_seed)?;
        print_report(&report, json);
        if !report.succeeded() {
            return Err(Failure::Failed(format!(
                "no collision-free IK solution for object {object}"
            )));
        }
        Ok(())
    }
}
