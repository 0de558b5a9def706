//! `homearm fuzz`: mutation fuzzing of the loaders and decoders that take outside data, on the
//! stable toolchain. Each target starts from real inputs (the shipped config, scenes and URDFs,
//! the golden recordings, zeroed and filled payloads), mutates them (bit flips, bytes set,
//! inserted or deleted, ranges duplicated, spliced from another seed, numbers replaced by edge
//! values, truncation) with a seeded generator, and feeds each to the loader under
//! `catch_unwind`: an error is the loader's answer, a panic is a finding (the input is saved).
//! A watchdog thread catches the other two kinds of finding: an input that takes longer than
//! the time limit (a hang) or makes the process's resident memory pass the memory limit; it
//! saves the input and ends the run (exit 1), since a loader cannot be stopped from outside.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The targets, by name.
pub const TARGETS: [&str; 11] = [
    "scene",
    "robot-settings",
    "planner-settings",
    "perception-settings",
    "grasp-settings",
    "system",
    "urdf",
    "mcap",
    "problems",
    "srdf",
    "payloads",
];

/// What one target's run found.
#[derive(Debug, Clone, Serialize)]
pub struct FuzzReport {
    pub target: String,
    pub iterations: u64,
    pub panics: u64,
    pub inputs_per_s: f64,
    /// Saved inputs that panicked (at most a few), and the first panic's message.
    pub findings: Vec<String>,
    pub first_panic: Option<String>,
}

/// The seeds of `target` from the repository (`repo`): its real inputs.
fn seeds(target: &str, repo: &Path) -> Vec<Vec<u8>> {
    let read = |p: PathBuf| std::fs::read(&p).unwrap_or_default();
    let dir_files = |d: PathBuf, ext: &str| -> Vec<Vec<u8>> {
        let mut files: Vec<PathBuf> = std::fs::read_dir(d)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == ext))
            .collect();
        files.sort();
        files.into_iter().map(read).collect()
    };
    let config = repo.join("config");
    match target {
        "scene" => dir_files(config.join("scenes"), "toml"),
        "planner-settings" => vec![read(config.join("planner.toml"))],
        "perception-settings" => vec![read(config.join("perception.toml"))],
        "grasp-settings" => vec![read(config.join("grasp.toml"))],
        "system" => vec![read(config.join("system.toml"))],
        "robot-settings" => vec![read(config.join("robot.toml"))],
        "urdf" => vec![
            read(repo.join("urdf/robots/homearm.urdf")),
            read(repo.join("urdf/robots/third_party/panda/panda.urdf")),
        ],
        "mcap" => dir_files(repo.join("tests/golden"), "mcap"),
        "problems" => vec![read(repo.join("services/problems/data/panda_examples.json"))],
        "srdf" => vec![read(repo.join("urdf/robots/third_party/panda/panda.srdf"))],
        _ => payload_seeds(),
    }
    .into_iter()
    .filter(|s| !s.is_empty())
    .collect()
}

/// Every payload type's zeroed bytes, each tagged by its index in the first byte.
fn payload_seeds() -> Vec<Vec<u8>> {
    use homearm_ipc_types::Payload;
    let mut out = Vec::new();
    macro_rules! zeroed {
        ($($t:ty),*) => {$(
            let mut b = vec![out.len() as u8];
            b.extend_from_slice(<$t>::boxed_zeroed().as_bytes());
            out.push(b);
        )*};
    }
    homearm_ipc_types::with_all_payloads!(zeroed);
    out
}

/// Decodes and validates `input` as the payload its first byte names.
fn decode_payload(input: &[u8]) {
    use homearm_ipc_types::Payload;
    let Some((&which, bytes)) = input.split_first() else {
        return;
    };
    let mut k = 0u8;
    macro_rules! check {
        ($($t:ty),*) => {$(
            if k == which {
                if let Some(p) = <$t>::from_bytes(bytes) {
                    let _ = p.validate();
                }
            }
            k += 1;
        )*};
    }
    homearm_ipc_types::with_all_payloads!(check);
    let _ = k;
}

/// A view deriver for our robot (loaded once per run), for the `mcap` target's export.
fn view_deriver() -> Option<crate::view::Deriver> {
    static ROBOT: std::sync::OnceLock<Option<homearm_urdf::Robot>> = std::sync::OnceLock::new();
    let robot = ROBOT
        .get_or_init(|| {
            homearm_urdf::Robot::from_settings(&crate::robot_cli::config_dir(None).join("robot.toml")).ok()
        })
        .clone()?;
    Some(crate::view::Deriver::new(robot, String::new()))
}

/// Feeds one input to `target`'s loader (files go through `scratch`, as users give them).
fn feed(target: &str, input: &[u8], scratch: &Path) {
    let text = String::from_utf8_lossy(input);
    let file = |ext: &str| {
        let p = scratch.join(format!("input.{ext}"));
        std::fs::write(&p, input).map(|_| p).ok()
    };
    match target {
        "scene" => {
            let _ = homearm_scene::Scene::parse(&text, "fuzz.toml");
        }
        "planner-settings" => {
            let _ = homearm_planner::settings::PlannerSettings::parse(&text, "fuzz.toml");
        }
        "perception-settings" => {
            let _ = homearm_perception::settings::PerceptionSettings::parse(&text, "fuzz.toml");
        }
        "grasp-settings" => {
            if let Some(p) = file("toml") {
                let _ = homearm_grasp_ik::settings::load(&p);
            }
        }
        "system" => {
            if let Some(p) = file("toml") {
                let _ = homearm_supervisor::System::load(&p);
            }
        }
        "robot-settings" => {
            // Beside the URDFs it names, as in the repository (see `prepare_scratch`).
            let p = scratch.join("config/robot.toml");
            if std::fs::write(&p, input).is_ok() {
                let _ = homearm_urdf::Robot::from_settings(&p);
            }
        }
        "urdf" => {
            let path = scratch.join("fuzz.urdf");
            let _ = homearm_urdf::RobotModel::from_urdf_str(&text, &path, &Default::default());
        }
        "mcap" => {
            if let Some(p) = file("mcap") {
                let _ = crate::recording::read_recording(&p);
                // `homearm export` reads the same bytes and derives the views from each payload.
                if let Some(mut d) = view_deriver() {
                    let _ = crate::export::export(&p, &scratch.join("export.mcap"), &mut d);
                }
            }
        }
        "problems" => {
            let path = Path::new("fuzz.json");
            // A problem file, checked against the Panda's arm and its worlds built, as `homearm
            // bench problems` does; the same bytes as an obstacle list.
            if let Ok(set) = homearm_problems::ProblemSet::from_text(&text, path)
                && let (model, chain) = panda_arm(scratch)
                && set.check_for(model, chain).is_ok()
            {
                set.families.values().flatten().for_each(|p| drop(p.world()));
            }
            let _ = homearm_problems::obstacles_from_text(&text, path);
        }
        "srdf" => {
            let (model, _) = panda_arm(scratch);
            if let Ok(s) = homearm_urdf::Srdf::from_text(&text, Path::new("fuzz.srdf"), model) {
                let _ = s.allowed_collisions(model);
            }
        }
        _ => decode_payload(input),
    }
}

/// The Panda's model and its SRDF's arm chain (loaded once per run from the repository's
/// `urdf/`, linked into `scratch`), for the problem and SRDF targets.
fn panda_arm(scratch: &Path) -> &'static (homearm_urdf::RobotModel, homearm_urdf::Chain) {
    static ARM: std::sync::OnceLock<(homearm_urdf::RobotModel, homearm_urdf::Chain)> =
        std::sync::OnceLock::new();
    ARM.get_or_init(|| {
        let dir = scratch.join("urdf/robots/third_party/panda");
        let mut robot = homearm_urdf::Robot::from_urdf(&dir.join("panda.urdf"), &Default::default())
            .expect("the vendored Panda loads");
        let srdf = homearm_urdf::Srdf::load(&dir.join("panda.srdf"), &robot.model).expect("its SRDF loads");
        robot.add_srdf(&srdf);
        let chain = robot.group("arm").expect("the SRDF's arm").clone();
        (robot.model, chain)
    })
}

/// Numbers an edge value may replace.
const EDGE_VALUES: [&[u8]; 10] = [
    b"0",
    b"-1",
    b"1e308",
    b"-1e308",
    b"nan",
    b"inf",
    b"18446744073709551616",
    b"1e-320",
    b"",
    b"\"\"",
];

/// One mutation of `seed` (`other`: another seed to splice from).
fn mutate(rng: &mut ChaCha8Rng, seed: &[u8], other: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let n = b.len();
        let at = if n == 0 { 0 } else { rng.random_range(0..n) };
        match rng.random_range(0..8) {
            0 if n > 0 => b[at] ^= 1 << rng.random_range(0..8),
            1 if n > 0 => b[at] = rng.random(),
            2 => b.insert(at, rng.random()),
            3 if n > 0 => {
                let end = (at + rng.random_range(1..64)).min(n);
                b.drain(at..end);
            }
            4 if n > 0 => {
                let end = (at + rng.random_range(1..256)).min(n);
                let copy = b[at..end].to_vec();
                b.splice(at..at, copy);
            }
            5 if !other.is_empty() => {
                let from = rng.random_range(0..other.len());
                let end = (from + rng.random_range(1..512)).min(other.len());
                b.splice(at..at, other[from..end].iter().copied());
            }
            6 => replace_number(rng, &mut b),
            _ => b.truncate(at),
        }
    }
    b
}

/// Replaces a run of digits by an edge value.
fn replace_number(rng: &mut ChaCha8Rng, b: &mut Vec<u8>) {
    let digits: Vec<usize> = (0..b.len()).filter(|&i| b[i].is_ascii_digit()).collect();
    if digits.is_empty() {
        return;
    }
    let start = digits[rng.random_range(0..digits.len())];
    let end = (start..b.len())
        .find(|&i| !b[i].is_ascii_digit() && b[i] != b'.')
        .unwrap_or(b.len());
    let v = EDGE_VALUES[rng.random_range(0..EDGE_VALUES.len())];
    b.splice(start..end, v.iter().copied());
}

/// The scratch folder's layout: `config/` for robot.toml, with `urdf` beside it (a link to
/// the repository's) so that its relative URDF path resolves.
fn prepare_scratch(scratch: &Path, repo: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(scratch.join("config"))?;
    let urdf = scratch.join("urdf");
    if !urdf.exists() {
        std::os::unix::fs::symlink(repo.join("urdf").canonicalize()?, urdf)?;
    }
    Ok(())
}

/// Limits per input that the watchdog enforces.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Longest time one input may take.
    pub input_ms: u64,
    /// Largest resident memory of the process.
    pub rss_mb: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            input_ms: 5_000,
            rss_mb: 4_096,
        }
    }
}

/// The input being fed, for the watchdog: its index, when it started, and its bytes.
#[derive(Default)]
struct Current {
    index: u64,
    started: Option<Instant>,
    input: Vec<u8>,
}

/// The process's resident memory, MiB (0 when /proc cannot say).
fn rss_mb() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    pages * 4096 / (1 << 20)
}

/// Watches the input being fed; past a limit it saves the input in `out` and exits (1).
fn spawn_watchdog(
    target: String,
    limits: Limits,
    out: PathBuf,
    current: std::sync::Arc<std::sync::Mutex<Current>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            std::thread::sleep(std::time::Duration::from_millis(10));
            let c = current.lock().expect("unpoisoned");
            let took = c.started.map_or(0, |t| t.elapsed().as_millis() as u64);
            let rss = rss_mb();
            let why = if took > limits.input_ms {
                format!("took more than {} ms (a hang)", limits.input_ms)
            } else if rss > limits.rss_mb {
                format!("grew the process to {rss} MiB (limit {} MiB)", limits.rss_mb)
            } else {
                continue;
            };
            let f = out.join(format!("{target}-{}.bin", c.index));
            let saved = std::fs::write(&f, &c.input).map_or("not saved".into(), |_| f.display().to_string());
            eprintln!(
                "homearm: fuzz {target}: input {} {why}; saved as {saved}",
                c.index
            );
            std::process::exit(1);
        }
    })
}

/// Runs `iterations` mutated inputs through `target`; panicking inputs are saved in `out`, as
/// is an input past `limits` (which ends the process).
pub fn run(
    target: &str,
    iterations: u64,
    seed: u64,
    repo: &Path,
    out: &Path,
    limits: Limits,
) -> std::io::Result<FuzzReport> {
    let seeds = seeds(target, repo);
    if seeds.is_empty() {
        return Err(std::io::Error::other(format!(
            "fuzz target '{target}': no seed inputs under {}",
            repo.display()
        )));
    }
    let scratch = out.join(format!("scratch-{target}-{}", std::process::id()));
    prepare_scratch(&scratch, repo)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut report = FuzzReport {
        target: target.to_string(),
        iterations,
        panics: 0,
        inputs_per_s: 0.0,
        findings: Vec::new(),
        first_panic: None,
    };
    let message = std::sync::Arc::new(std::sync::Mutex::new(None::<String>));
    let hook = std::panic::take_hook();
    let m = message.clone();
    std::panic::set_hook(Box::new(move |info| {
        *m.lock().expect("unpoisoned") = Some(info.to_string())
    }));
    let current = std::sync::Arc::new(std::sync::Mutex::new(Current::default()));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watchdog = spawn_watchdog(target.into(), limits, out.into(), current.clone(), stop.clone());
    let t0 = Instant::now();
    for i in 0..iterations {
        let k = (i as usize) % seeds.len();
        let input = mutate(&mut rng, &seeds[k], &seeds[(k + 1) % seeds.len()]);
        *current.lock().expect("unpoisoned") = Current {
            index: i,
            started: Some(Instant::now()),
            input: input.clone(),
        };
        let fed = catch_unwind(AssertUnwindSafe(|| feed(target, &input, &scratch)));
        current.lock().expect("unpoisoned").started = None;
        if fed.is_err() {
            report.panics += 1;
            report.first_panic = report
                .first_panic
                .take()
                .or(message.lock().expect("unpoisoned").take());
            if report.findings.len() < 5 {
                let f = out.join(format!("{target}-{i}.bin"));
                std::fs::write(&f, &input)?;
                report.findings.push(f.display().to_string());
            }
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = watchdog.join();
    std::panic::set_hook(hook);
    report.inputs_per_s = iterations as f64 / t0.elapsed().as_secs_f64().max(1e-9);
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(report)
}
