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
        let v = homearm_cli::grasp_cli::grasp_json(&dir, &scene, object, side, random_seed)?;
        if json {
            print_json(&v);
        } else {
            println!(
                "{} for object {object} ({} arm): theta_best {:.1} deg, {:.2} ms",
                v["outcome"],
                arm,
                v["theta_best_deg"].as_f64().unwrap_or(f64::NAN),
                v["request_ms"].as_f64().unwrap_or(0.0)
            );
            for g in v["grasps"].as_array().into_iter().flatten() {
                println!(
                    "  theta {:7.1} deg: {} IK solutions, best weighted distance {}",
                    g["theta_deg"].as_f64().unwrap_or(0.0),
                    g["ik"].as_array().map(|a| a.len()).unwrap_or(0),
                    g["ik"][0]["weighted_distance"]
                );
            }
        }
        if v["outcome"] != "Success" {
            return Err(Failure::Failed(format!(
                "no collision-free IK solution for object {object}"
            )));
        }
        Ok(())
    }
}
