//! The `homearm` CLI's logic, as plain functions; `main.rs` only parses arguments and prints.

pub mod bench;
pub mod bench_chaos;
pub mod bench_perception;
pub mod bench_pick;
pub mod bench_plan;
pub mod bench_qp;
pub mod bench_sim;
pub mod export;
pub mod fuzz;
pub mod grasp_cli;
pub mod latency;
pub mod lifecycle;
pub mod live_view;
pub mod pick;
pub mod picture;
pub mod plan_cli;
pub mod plan_pool;
pub mod plots;
pub mod problems_cli;
pub mod recording;
pub mod replay;
pub mod report;
pub mod reserved;
pub mod robot_cli;
pub mod seeds_cli;
pub mod system;
pub mod tidy;
pub mod traffic;
pub mod view;

/// Unusable user input (a file, a field, an argument): the CLI reports it and exits with code 2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputError(pub String);

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// A typed library error about a user's input (a settings file, a robot model, a scene, a
/// planner's seed) as the CLI reports it.
macro_rules! input_error_from {
    ($($t:ty),*) => {
        $(impl From<$t> for InputError {
            fn from(e: $t) -> Self {
                InputError(e.to_string())
            }
        })*
    };
}

input_error_from!(
    homearm_settings::SettingsError,
    homearm_urdf::ModelError,
    homearm_scene::SceneError,
    homearm_planner::PlannerError,
    homearm_sim::SimError
);

/// A path as reports show it: relative to the current folder when it lies inside it (so results
/// written in a clone name files of the repository, not of the machine that made them).
pub fn shown_path(path: &std::path::Path) -> String {
    let rel = std::env::current_dir()
        .ok()
        .and_then(|cwd| path.strip_prefix(cwd).ok().map(std::path::Path::to_path_buf));
    rel.unwrap_or_else(|| path.to_path_buf()).display().to_string()
}

/// Checks before any work that option `flag`, when given, names a file that can be written: its
/// folder exists, it is not itself a folder, and it ends in `.{extension}` when one is required
/// (so a long benchmark does not run to lose its result at the end).
pub fn check_output(
    flag: &str,
    path: Option<&std::path::Path>,
    extension: Option<&str>,
) -> Result<(), InputError> {
    let Some(path) = path else {
        return Ok(());
    };
    let fail = |why: &str| Err(InputError(format!("{flag} {}: {why}", path.display())));
    if path.is_dir() {
        return fail("is a folder; give a file");
    }
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    if !folder.is_dir() {
        return fail(&format!("the folder {} does not exist", folder.display()));
    }
    if let Some(ext) = extension
        && !path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case(ext))
    {
        return fail(&format!("accepted: a .{ext} file"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::check_output;
    use std::path::Path;

    #[test]
    fn outputs_are_checked_before_the_work() {
        let dir = std::env::temp_dir();
        assert_eq!(
            check_output("--plot", Some(&dir.join("a.png")), Some("png")),
            Ok(())
        );
        assert_eq!(check_output("--out", Some(Path::new("plan.json")), None), Ok(()));
        assert_eq!(check_output("--out", None, None), Ok(()));
        for (path, ext, needle) in [
            (dir.clone(), None, "is a folder"),
            (
                dir.join("nonexistent-homearm-folder/a.png"),
                Some("png"),
                "does not exist",
            ),
            (dir.join("a.jpg"), Some("png"), "accepted: a .png file"),
            (dir.join("a"), Some("png"), "accepted: a .png file"),
        ] {
            let e = check_output("--plot", Some(&path), ext).unwrap_err();
            assert!(e.0.starts_with("--plot ") && e.0.contains(needle), "{e}");
        }
    }
}
