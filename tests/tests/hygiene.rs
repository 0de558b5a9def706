//! Test hygiene: no test leaves iceoryx2 files behind. Every test names its system with
//! `homearm_test_support::unique_prefix` (`t<tag>_<pid>_<n>`), so the files of a prefix whose test
//! process has ended are leftovers. This test runs every such prefix it finds in `/dev/shm` and
//! under iceoryx2's root folder through the supervisor's cleanup (so the next run starts clean)
//! and fails naming what it found. It sees the test processes that ended before it runs; `.ci/run`
//! runs it once more after the whole suite.

use std::collections::BTreeSet;
use std::path::Path;

use homearm_runtime::IpcConfig;

/// The test prefix a file of iceoryx2 is named with (`hma_<prefix>_...`) and its test's pid.
fn test_prefix(file_name: &str) -> Option<(String, u32)> {
    let rest = file_name.strip_prefix("hma_t")?;
    let parts: Vec<&str> = rest.split('_').collect();
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    // t<tag>_<pid>_<n>: the first two all-digit fields after the tag's first field.
    let i = (1..parts.len().saturating_sub(1)).find(|&i| digits(parts[i]) && digits(parts[i + 1]))?;
    let pid = parts[i].parse().ok()?;
    Some((format!("t{}", parts[..=i + 1].join("_")), pid))
}

fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

fn names_under(dir: &Path, out: &mut Vec<String>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if e.path().is_dir() {
            names_under(&e.path(), out);
        }
        out.extend(e.file_name().to_str().map(String::from));
    }
}

#[test]
fn tests_that_ended_left_no_iceoryx2_files() {
    let mut names = Vec::new();
    names_under(Path::new("/dev/shm"), &mut names);
    names_under(&IpcConfig::new("probe").effective_root(), &mut names);
    let me = std::process::id();
    let ended: BTreeSet<String> = names
        .iter()
        .filter_map(|n| test_prefix(n))
        .filter(|(_, pid)| *pid != me && !alive(*pid))
        .map(|(prefix, _)| prefix)
        .collect();
    let mut left = Vec::new();
    for prefix in &ended {
        let removed = homearm_supervisor::cleanup::remove_residue(&IpcConfig::new(prefix));
        if !removed.is_empty() {
            left.push(format!("{prefix}: {} files", removed.len()));
        }
    }
    assert!(
        left.is_empty(),
        "tests left iceoryx2 files (now removed): {left:?}"
    );
}

#[test]
fn test_prefixes_are_read_from_file_names() {
    assert_eq!(
        test_prefix("hma_tpick_restart_1234_7_0354a209029e.data"),
        Some(("tpick_restart_1234_7".to_string(), 1234))
    );
    assert_eq!(
        test_prefix("hma_tsim_99_0_abc.service"),
        Some(("tsim_99_0".to_string(), 99))
    );
    assert_eq!(test_prefix("hma_homearm_0354a2_12.data"), None);
    assert_eq!(test_prefix("hma_tsim_abc"), None);
}
