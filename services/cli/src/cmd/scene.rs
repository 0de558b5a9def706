//! `homearm scene check / show / generate`.

use super::*;

#[derive(Subcommand)]
pub enum SceneCommand {
    /// Validate a scene file (exit 0, or the error and exit 2).
    Check(Check),
    /// Objects, surfaces and the base pose in the robot's base frame.
    Show(Show),
    /// A random cluttered tabletop scene, reproducible from the seed.
    Generate(Generate),
}

impl SceneCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Check(c) => c.run(cfg),
            Self::Show(c) => c.run(cfg),
            Self::Generate(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct Check {
    file: PathBuf,
}

impl Check {
    pub fn run(self, _cfg: Option<&Path>) -> Result<(), Failure> {
        let Self { file } = self;
        let scene = homearm_scene::Scene::load(&file).map_err(|e| InputError(e.to_string()))?;
        println!(
            "{}: ok ({} surfaces, {} objects)",
            file.display(),
            scene.file.surfaces.len(),
            scene.objects.len()
        );
        Ok(())
    }
}

#[derive(Args)]
pub struct Show {
    file: PathBuf,
    #[arg(long)]
    json: bool,
}

impl Show {
    pub fn run(self, _cfg: Option<&Path>) -> Result<(), Failure> {
        let Self { file, json } = self;
        let scene = homearm_scene::Scene::load(&file).map_err(|e| InputError(e.to_string()))?;
        print_report(&homearm_scene::show::SceneShow::of(&scene), json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Generate {
    #[arg(long)]
    seed: u64,
    #[arg(long, default_value_t = 8)]
    objects: usize,
    /// Put a bin (named `bin`) on the floor beside the table, at the robot's right, for
    /// `homearm tidy` and `pick --place-into bin`; `--bin false` leaves it out.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, value_name = "true|false")]
    bin: bool,
    /// Write it here (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
}

impl Generate {
    pub fn run(self, _cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            seed,
            objects,
            bin,
            out,
        } = self;
        if objects == 0 || objects > 30 {
            return Err(InputError(format!("--objects {objects}: accepted 1..=30")).into());
        }
        let mut scene = homearm_scene::generate(seed, objects).map_err(|e| Failure::Failed(e.to_string()))?;
        if bin {
            scene = homearm_scene::with_bin(scene).map_err(|e| Failure::Failed(e.to_string()))?;
        }
        let text = format!(
            "# homearm scene generate --seed {seed} --objects {objects} --bin {bin}\n{}",
            scene.to_toml()
        );
        match out {
            Some(p) => {
                homearm_supervisor::os::write_atomic(&p, text.as_bytes())
                    .map_err(|e| Failure::Failed(format!("{}: {e}", p.display())))?;
                eprintln!("wrote {}", p.display());
            }
            None => print!("{text}"),
        }
        Ok(())
    }
}
