//! The system file as the CLI uses it: loaded with the CLI's input error, moved onto another
//! scene, and the binaries it names built when a fresh checkout lacks them.

use std::path::Path;

pub use homearm_supervisor::system::{Instance, RestartPolicy, System};

use crate::InputError;

/// The supervisor's binary, next to `homearm`.
pub const SUPERVISOR_BINARY: &str = "homearm-supervisor";

impl From<homearm_supervisor::SystemError> for InputError {
    fn from(e: homearm_supervisor::SystemError) -> Self {
        InputError(e.to_string())
    }
}

/// Reads and validates a system file; every error names the file and the field.
pub fn load(path: &Path) -> Result<System, InputError> {
    Ok(System::load(path)?)
}

/// `system` with every process's `--scene` argument replaced by `scene` (an absolute
/// path), written beside the state (`<state_dir>/scene-system.toml`) and loaded from there;
/// the state and configuration folders stay the same, so it is the same system to `up`,
/// `down` and `status`, and its services read the same configuration.
pub fn with_scene(system: &System, scene: &Path) -> Result<System, InputError> {
    let fail = |m: String| InputError(format!("{}: {m}", system.path.display()));
    let scene =
        std::fs::canonicalize(scene).map_err(|e| InputError(format!("--scene {}: {e}", scene.display())))?;
    let text = homearm_settings::read(&system.path).map_err(|e| fail(e.message))?;
    let mut doc: toml::Table = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
    if let Some(toml::Value::Array(procs)) = doc.get_mut("process") {
        for p in procs.iter_mut() {
            if let Some(toml::Value::Array(args)) = p.get_mut("args")
                && let Some(k) = args.iter().position(|a| a.as_str() == Some("--scene"))
                && k + 1 < args.len()
            {
                args[k + 1] = toml::Value::String(scene.display().to_string());
            }
        }
    }
    let sup = doc
        .entry("supervisor")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = sup {
        let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
        t.insert(
            "state_dir".into(),
            toml::Value::String(abs(&system.state_dir).display().to_string()),
        );
        t.insert(
            "config_dir".into(),
            toml::Value::String(abs(&system.config_dir).display().to_string()),
        );
    }
    std::fs::create_dir_all(&system.state_dir)
        .map_err(|e| fail(format!("{}: {e}", system.state_dir.display())))?;
    let out = system.state_dir.join("scene-system.toml");
    homearm_supervisor::os::write_atomic(
        &out,
        toml::to_string(&doc).map_err(|e| fail(e.to_string()))?.as_bytes(),
    )
    .map_err(|e| fail(format!("{}: {e}", out.display())))?;
    load(&out)
}

/// `cargo run --release --bin homearm -- pick` on a fresh checkout builds only the `homearm`
/// binary; the services it starts are other packages' binaries. When some binary of the system
/// file is missing next to `homearm` and `homearm` runs from a cargo target folder of a
/// workspace, this builds the workspace's binaries once (`cargo build --bins`, same profile),
/// its output on stderr so that stdout stays JSON-only.
pub fn build_missing_binaries(system_file: &Path) -> Result<(), InputError> {
    let Ok(text) = homearm_settings::read(system_file) else {
        return Ok(());
    };
    let Ok(doc) = toml::from_str::<toml::Table>(&text) else {
        return Ok(());
    };
    let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    else {
        return Ok(());
    };
    let missing = !dir.join(SUPERVISOR_BINARY).is_file()
        || doc
            .get("process")
            .and_then(|p| p.as_array())
            .into_iter()
            .flatten()
            .filter_map(|p| p.get("binary").and_then(|b| b.as_str()))
            .any(|b| Path::new(b).components().count() == 1 && !dir.join(b).is_file());
    let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let target = dir.parent();
    let root = target.and_then(Path::parent);
    let in_cargo_target = matches!(profile, "release" | "debug")
        && target.and_then(|t| t.file_name()).is_some_and(|n| n == "target")
        && root.is_some_and(|r| r.join("Cargo.toml").is_file());
    if !missing || !in_cargo_target {
        return Ok(());
    }
    let root = root.expect("checked");
    eprintln!("homearm: building the service binaries once (cargo build --bins)...");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = std::process::Command::new(cargo);
    cmd.current_dir(root).args(["build", "--workspace", "--bins"]);
    if profile == "release" {
        cmd.arg("--release");
    }
    let status = cmd
        .stdout(std::process::Stdio::from(std::io::stderr()))
        .status()
        .map_err(|e| InputError(format!("cannot run cargo to build the services: {e}")))?;
    if !status.success() {
        return Err(InputError(format!(
            "building the services failed ({status}); run `cargo build --release` in {}",
            root.display()
        )));
    }
    Ok(())
}
