//! `homearm bench ...`: the benchmarks that print JSON.

use super::*;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// With the grasp heuristic (ranked IK goals) against without it (the grasp position as a
    /// Cartesian constraint, the natural configuration as a cost) on the Table II protocol.
    Heuristic(Heuristic),
    /// Natural-IK goals against randomly ordered IK goals on the Table II protocol (TrajOpt
    /// pool): planning times and path quality.
    IkChoice(IkChoice),
    /// Planning time against the obstacle mesh's triangle count (the paper's Fig. 11): the table2
    /// surfaces as one mesh of about 1k to 200k triangles, from the hang start.
    Triangles(Triangles),
    /// The paper's Table II: 198 positions of a cylinder on config/scenes/table2.toml, each
    /// planned from the hang and the wing start by BiRRT, the TrajOpt pool and the portfolio
    /// (in threads of this process). --quick: 40 of the positions.
    Table2(Table2),
    /// The perception pipeline on sim-rendered frames of generated cluttered scenes: time per
    /// frame on one core, objects found, centre/radius/height errors against ground truth.
    Perception(Perception),
    /// `homearm pick` (the nearest graspable cylinder, or `--object LABEL`) on generated cluttered
    /// scenes, each on a freshly started system: success rate, failure reasons, stage latencies,
    /// and the time from a depth frame's capture to a plan ready.
    Pick(PickBench),
    /// `homearm tidy` on generated scenes (with a bin beside the table), each on a freshly
    /// started system: of the objects that fit the open hand and some arm reaches (ground
    /// truth), the share that ended in the bin; objects per minute, collisions, objects knocked
    /// over.
    Tidy(TidyBench),
    /// Picks on generated scenes, each on a freshly started system with one service (the sim,
    /// perception, grasp-ik, a planner member or the supervisor) `kill -9`ed at a random moment
    /// of a random stage: outcomes per victim and stage, time until the system is whole again,
    /// hangs, orphaned processes, files left after `down`, and the next undisturbed pick.
    Chaos(ChaosBench),
    /// Time the simulator's 640x480 depth render (one core) on a scene.
    Depth(Depth),
    /// The simulator's step cost in this process (no IPC, no other load), physics on and off:
    /// on each generated scene the right arm picks the nearest object grasp-ik has a goal for
    /// (from the wing straight to the goal, approach, close, carry back to the wing, open).
    Sim(SimBench),
    /// QP solvers on recorded TrajOpt subproblems of the Table II protocol (the repository's
    /// services/planner/data/table2_subproblems.mcap), each against Clarabel solved tightly.
    /// `--record` makes the file again from the current planner.
    Qp(QpBench),
    /// TrajOpt's race from hang on generated cluttered scenes with and without learned seeds
    /// (`homearm seeds learn`): the settings' racing seeds, those plus each learned seed, each
    /// learned seed in place of each racing one, the learned seeds alone; success, planning
    /// time, whose plan came back.
    Seeds(SeedsBench),
    /// Every problem of a problem file (`homearm problems generate`, or anyone's in that format)
    /// planned by each planner, for any robot (--urdf, --srdf, --group or --base/--tip): per
    /// family and planner, solved, time to a validated trajectory, path length, clearance.
    Problems(ProblemsBench),
}

impl BenchCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Heuristic(c) => c.run(cfg),
            Self::IkChoice(c) => c.run(cfg),
            Self::Triangles(c) => c.run(cfg),
            Self::Table2(c) => c.run(cfg),
            Self::Perception(c) => c.run(cfg),
            Self::Pick(c) => c.run(cfg),
            Self::Tidy(c) => c.run(cfg),
            Self::Chaos(c) => c.run(cfg),
            Self::Depth(c) => c.run(cfg),
            Self::Sim(c) => c.run(cfg),
            Self::Qp(c) => c.run(cfg),
            Self::Seeds(c) => c.run(cfg),
            Self::Problems(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct Heuristic {
    #[arg(long)]
    quick: bool,
    #[arg(long, default_value_t = 10000)]
    deadline_ms: u64,
    #[arg(long)]
    json: bool,
}

impl Heuristic {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            quick,
            deadline_ms,
            json,
        } = self;
        grid_bench(cfg, quick, deadline_ms, json, |dir, deadline, bar| {
            homearm_cli::bench_plan::heuristic(dir, quick, deadline, |_| bar.inc(1))
        })?;
        Ok(())
    }
}

#[derive(Args)]
pub struct IkChoice {
    #[arg(long)]
    quick: bool,
    #[arg(long, default_value_t = 10000)]
    deadline_ms: u64,
    /// Seed of the random goal order.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long)]
    json: bool,
}

impl IkChoice {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            quick,
            deadline_ms,
            seed,
            json,
        } = self;
        grid_bench(cfg, quick, deadline_ms, json, |dir, deadline, bar| {
            homearm_cli::bench_plan::ik_choice(dir, quick, deadline, seed, |_| bar.inc(1))
        })?;
        Ok(())
    }
}

#[derive(Args)]
pub struct Triangles {
    /// Positions of the Table II grid planned per mesh size.
    #[arg(long, default_value_t = 10)]
    poses: usize,
    /// Triangle counts (approximate), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1000,5000,20000,50000,100000,200000"
    )]
    triangles: Vec<usize>,
    /// Planners, comma-separated: birrt, trajopt, portfolio.
    #[arg(long, value_delimiter = ',', default_value = "birrt,trajopt")]
    planners: Vec<String>,
    #[arg(long, default_value_t = 10000)]
    deadline_ms: u64,
    /// How the planner sees the mesh: `pieces` (convex pieces per cell, the planner's way)
    /// or `exact` (parry's triangle mesh, for comparison).
    #[arg(long, default_value = "pieces")]
    mesh: String,
    /// Cell size of the convex pieces, metres.
    #[arg(long, default_value_t = 0.1)]
    cell_m: f64,
    /// Also draw median planning time per mesh size to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

impl Triangles {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            poses,
            triangles,
            planners,
            deadline_ms,
            mesh,
            cell_m,
            plot,
            json,
        } = self;
        use homearm_cli::bench_plan;
        let piece_cell_m = match mesh.as_str() {
            "pieces" if cell_m.is_finite() && cell_m > 0.0 => Some(cell_m),
            "pieces" => return Err(InputError(format!("--cell-m {cell_m}: must be above 0")).into()),
            "exact" => None,
            o => return Err(InputError(format!("--mesh '{o}': accepted pieces, exact")).into()),
        };
        let deadline = deadline_arg(deadline_ms)?;
        if poses == 0 || triangles.iter().any(|t| !(12..=1_000_000).contains(t)) {
            return Err(
                InputError("--poses must be above 0; --triangles between 12 and 1000000".into()).into(),
            );
        }
        let planners = planners
            .iter()
            .map(|p| homearm_cli::plan_cli::PlannerChoice::parse(p))
            .collect::<Result<Vec<_>, _>>()?;
        homearm_cli::check_output("--plot", plot.as_deref(), Some("png"))?;
        let dir = robot_cli::config_dir(cfg);
        let bar = progress_bar(poses * triangles.len() * planners.len(), "plans");
        let report =
            bench_plan::triangles(&dir, &triangles, poses, &planners, deadline, piece_cell_m, |m| {
                bar.set_message(m.to_string());
                bar.inc(1);
            })?;
        bar.finish_and_clear();
        if let Some(path) = &plot {
            let mut cats: Vec<String> = Vec::new();
            for p in &report.points {
                let c = p.triangles.to_string();
                if !cats.contains(&c) {
                    cats.push(c);
                }
            }
            let names: Vec<&str> = planners.iter().map(|p| p.name()).collect();
            let series: Vec<homearm_cli::plots::Series> = names
                .iter()
                .map(|&n| homearm_cli::plots::Series {
                    name: n,
                    values: report
                        .points
                        .iter()
                        .filter(|p| p.planner == n)
                        .map(|p| p.median_ms.unwrap_or(0.0))
                        .collect(),
                })
                .collect();
            homearm_cli::plots::grouped_bars_log(
                path,
                "Planning time against obstacle mesh triangles (hang start)",
                "median planning time, ms",
                &cats,
                &series,
            )
            .map_err(|e| Failure::Failed(e.to_string()))?;
        }
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Table2 {
    #[arg(long)]
    quick: bool,
    /// Planning time allowed per plan, ms (the paper's bins go to 10 s).
    #[arg(long, default_value_t = 10000)]
    deadline_ms: u64,
    /// Planners to run, comma-separated: birrt, trajopt, portfolio.
    #[arg(long, value_delimiter = ',', default_value = "birrt,trajopt,portfolio")]
    planners: Vec<String>,
    /// Another scene: the same grid of positions (base frame), the target cylinder added to it
    /// on whatever surface is under each (positions without one are skipped).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Also write one CSV row per plan to this file.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Also draw the planning-time histograms (Figs. 9 and 10) to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

impl Table2 {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            quick,
            deadline_ms,
            planners,
            scene,
            csv,
            plot,
            json,
        } = self;
        use homearm_cli::bench_plan;
        let deadline = deadline_arg(deadline_ms)?;
        let planners = planners
            .iter()
            .map(|p| homearm_cli::plan_cli::PlannerChoice::parse(p))
            .collect::<Result<Vec<_>, _>>()?;
        homearm_cli::check_output("--csv", csv.as_deref(), None)?;
        homearm_cli::check_output("--plot", plot.as_deref(), Some("png"))?;
        let dir = robot_cli::config_dir(cfg);
        let o = bench_plan::Table2Options {
            quick,
            goal_choice: homearm_grasp_ik::request::GoalChoice::Natural,
            deadline,
            planners: planners.clone(),
            starts: vec!["hang".into(), "wing".into()],
            scene,
        };
        let total = bench_plan::table2_grid(quick).len() * o.starts.len() * planners.len();
        let bar = progress_bar(total, "plans");
        let (report, runs) = bench_plan::table2(&dir, &o, |r| {
            bar.set_message(format!(
                "{} from {}: {} {:.0} ms",
                r.planner,
                r.start,
                r.outcome.name(),
                r.plan_ms
            ));
            bar.inc(1);
        })?;
        bar.finish_and_clear();
        if let Some(path) = &csv {
            homearm_supervisor::os::write_atomic(path, bench_plan::runs_csv(&runs).as_bytes())
                .map_err(|e| InputError(format!("--csv {}: {e}", path.display())))?;
        }
        if let Some(path) = &plot {
            bench_plan::plot_histogram(path, "Table II: planning times", &runs, &planners, &o.starts)
                .map_err(|e| Failure::Failed(e.to_string()))?;
        }
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Perception {
    #[command(flatten)]
    generated: GeneratedScenes,
    /// Frames per scene.
    #[arg(long, default_value_t = 10)]
    frames: usize,
    #[arg(long)]
    json: bool,
}

impl Perception {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            generated:
                GeneratedScenes {
                    scenes,
                    seed,
                    objects,
                },
            frames,
            json,
        } = self;
        let dir = robot_cli::config_dir(cfg);
        let o = homearm_cli::bench_perception::Options {
            scenes,
            seed,
            objects,
            frames,
        };
        let bar = progress_bar(scenes, "scenes");
        let report = homearm_cli::bench_perception::perception(&dir, &o, || bar.inc(1))?;
        bar.finish_and_clear();
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct PickBench {
    #[command(flatten)]
    system: SystemArg,
    #[command(flatten)]
    generated: GeneratedScenes,
    /// Pick an object with this detection label (bottle, can, cup, glass, jar, tea_box,
    /// cereal_box) instead of the nearest graspable cylinder; scenes without one are skipped.
    #[arg(long)]
    object: Option<String>,
    /// Planning time allowed per pick (default: config/planner.toml's default_deadline_ms).
    #[arg(long)]
    deadline_ms: Option<u64>,
    #[arg(long)]
    json: bool,
}

impl PickBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            generated:
                GeneratedScenes {
                    scenes,
                    seed,
                    objects,
                },
            object,
            deadline_ms,
            json,
        } = self;
        let dir = robot_cli::config_dir(cfg);
        let deadline = planning_deadline(&dir, deadline_ms)?;
        let sys = system.load(cfg)?;
        let o = homearm_cli::bench_pick::Options {
            scenes,
            seed,
            objects,
            deadline,
            label: object,
        };
        let bar = progress_bar(scenes, "picks");
        let report = homearm_cli::bench_pick::bench_pick(&sys, &dir, &o, |r| {
            bar.set_message(r.map_or("skipped", |r| r.name()));
            bar.inc(1)
        })?;
        bar.finish_and_clear();
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct TidyBench {
    #[command(flatten)]
    system: SystemArg,
    #[command(flatten)]
    generated: GeneratedScenes,
    /// Planning time allowed per plan (default: config/planner.toml's default_deadline_ms).
    #[arg(long)]
    deadline_ms: Option<u64>,
    #[arg(long)]
    json: bool,
}

impl TidyBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            generated:
                GeneratedScenes {
                    scenes,
                    seed,
                    objects,
                },
            deadline_ms,
            json,
        } = self;
        let dir = robot_cli::config_dir(cfg);
        let deadline = planning_deadline(&dir, deadline_ms)?;
        let sys = system.load(cfg)?;
        let o = homearm_cli::tidy::BenchOptions {
            scenes,
            seed,
            objects,
            deadline,
        };
        let bar = progress_bar(scenes, "scenes");
        let report = homearm_cli::tidy::bench_tidy(&sys, &dir, &o, |r| {
            bar.set_message(format!("{}/{} in the bin", r.in_bin.len(), r.graspable.len()));
            bar.inc(1)
        })?;
        bar.finish_and_clear();
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct ChaosBench {
    #[command(flatten)]
    system: SystemArg,
    /// Picks, each on a generated scene (seed + i) with one kill.
    #[arg(long, default_value_t = 10)]
    picks: usize,
    /// Seed of the scenes and of the victims, stages and moments chosen.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The services to choose each pick's victim from.
    #[arg(long, default_value = "sim,perception,grasp-ik,planner,supervisor")]
    victims: String,
    /// Objects per scene.
    #[arg(long, default_value_t = 10)]
    objects: usize,
    /// Planning time allowed per pick (default: config/planner.toml's default_deadline_ms).
    #[arg(long)]
    deadline_ms: Option<u64>,
    /// A pick still running this long after it started counts as a hang.
    #[arg(long, default_value_t = 120_000)]
    pick_limit_ms: u64,
    #[arg(long)]
    json: bool,
}

impl ChaosBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let dir = robot_cli::config_dir(cfg);
        let o = homearm_cli::bench_chaos::Options {
            picks: self.picks,
            seed: self.seed,
            victims: homearm_cli::bench_chaos::parse_victims(&self.victims)?,
            objects: self.objects,
            deadline: planning_deadline(&dir, self.deadline_ms)?,
            pick_limit: std::time::Duration::from_millis(self.pick_limit_ms),
        };
        o.check()?;
        let sys = self.system.load(cfg)?;
        let bar = progress_bar(o.picks, "picks");
        let report = homearm_cli::bench_chaos::bench_chaos(&sys, &dir, &o, |r| {
            bar.set_message(format!(
                "{} at {}: {}",
                r.victim,
                r.killed_stage.unwrap_or("-"),
                r.outcome
            ));
            bar.inc(1)
        })?;
        bar.finish_and_clear();
        print_report(&report, self.json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Depth {
    /// Scene (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    #[arg(long, default_value_t = 60)]
    frames: usize,
    #[arg(long)]
    json: bool,
}

impl Depth {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self { scene, frames, json } = self;
        if frames == 0 {
            return Err(InputError("--frames must be at least 1".into()).into());
        }
        let dir = robot_cli::config_dir(cfg);
        let scene = scene.unwrap_or_else(|| dir.join("scenes/kitchen_table.toml"));
        print_report(
            &homearm_cli::bench::depth(&dir.join("robot.toml"), &scene, frames)?,
            json,
        );
        Ok(())
    }
}

#[derive(Args)]
pub struct SimBench {
    /// Generated scenes.
    #[arg(long, default_value_t = 10)]
    scenes: usize,
    /// Seed of the first scene (scene i uses seed + i).
    #[arg(long, default_value_t = 101)]
    seed: u64,
    /// Objects per generated scene.
    #[arg(long, default_value_t = 10)]
    objects: usize,
    #[arg(long)]
    json: bool,
}

impl SimBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        if self.scenes == 0 || self.objects == 0 {
            return Err(InputError("--scenes and --objects must be at least 1".into()).into());
        }
        let dir = robot_cli::config_dir(cfg);
        let report = homearm_cli::bench_sim::sim_steps(&dir, self.scenes, self.seed, self.objects)?;
        print_report(&report, self.json);
        Ok(())
    }
}

#[derive(Args)]
pub struct QpBench {
    /// The recorded subproblems (default: services/planner/data/table2_subproblems.mcap).
    #[arg(long)]
    file: Option<PathBuf>,
    /// Record them first (the Table II protocol, every racing seed alone from both starts) and
    /// write the file.
    #[arg(long)]
    record: bool,
    /// With --record: the 40 positions of `bench table2 --quick`.
    #[arg(long)]
    quick: bool,
    /// With --record: how many subproblems to keep, evenly spread over those made.
    #[arg(long, default_value_t = 200)]
    keep: usize,
    /// Solves per subproblem and solver (the median is taken).
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    #[arg(long)]
    json: bool,
}

impl QpBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            file,
            record,
            quick,
            keep,
            repeat,
            json,
        } = self;
        use homearm_cli::bench_qp;
        if repeat == 0 || keep == 0 {
            return Err(InputError("--repeat and --keep must be at least 1".into()).into());
        }
        if (quick || keep != 200) && !record {
            return Err(InputError("--quick and --keep are options of --record".into()).into());
        }
        let dir = robot_cli::config_dir(cfg);
        let file = file.unwrap_or_else(|| bench_qp::default_file(&dir));
        if record {
            homearm_cli::check_output("--file", Some(&file), Some("mcap"))?;
            let made = bench_qp::record(&dir, quick, keep)?;
            bench_qp::write(&file, &made)?;
            eprintln!(
                "wrote {} subproblems to {}",
                made.len(),
                homearm_cli::shown_path(&file)
            );
        }
        if !file.exists() {
            return Err(InputError(format!(
                "--file {}: no such file (the repository's services/planner/data/table2_subproblems.mcap; --record makes one)",
                file.display()
            ))
            .into());
        }
        let subproblems = bench_qp::read(&file)?;
        print_report(&bench_qp::bench(&subproblems, repeat), json);
        Ok(())
    }
}

#[derive(Args)]
pub struct ProblemsBench {
    /// The problem file (JSON).
    file: PathBuf,
    #[command(flatten)]
    arm: super::problems::ArmArgs,
    /// Planners, comma-separated: birrt, trajopt, portfolio.
    #[arg(long, default_value = "birrt,trajopt,portfolio")]
    planners: String,
    /// Only these families (comma-separated; default: every family of the file).
    #[arg(long, value_delimiter = ',')]
    family: Vec<String>,
    /// Planning time allowed per problem.
    #[arg(long, default_value_t = 1000)]
    deadline_ms: u64,
    /// Clearance every validated state keeps from the obstacles, metres (the field's: 0, no
    /// penetration of the exact geometry).
    #[arg(long, default_value_t = 0.0)]
    clearance_m: f64,
    /// Write each plan as DIR/FAMILY-INDEX-PLANNER.json (`homearm plan --json`'s shape).
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Draw the median times per family and planner into this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

impl ProblemsBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        use homearm_cli::problems_cli;
        let choices = problems_cli::parse_planners(&self.planners)?;
        let deadline = deadline_arg(self.deadline_ms)?;
        homearm_cli::check_output("--plot", self.plot.as_deref(), Some("png"))?;
        if let Some(d) = &self.out_dir {
            std::fs::create_dir_all(d).map_err(|e| InputError(format!("--out-dir {}: {e}", d.display())))?;
        }
        let mut set =
            homearm_problems::ProblemSet::load(&self.file).map_err(|e| InputError(e.to_string()))?;
        if let Some(f) = self.family.iter().find(|f| !set.families.contains_key(*f)) {
            return Err(InputError(format!(
                "--family '{f}': {} has the families {}",
                self.file.display(),
                set.families.keys().cloned().collect::<Vec<_>>().join(", ")
            ))
            .into());
        }
        if !self.family.is_empty() {
            set.families.retain(|k, _| self.family.contains(k));
        }
        let arm = self.arm.load(cfg, self.clearance_m)?;
        set.check_for(&arm.robot.model, &arm.chain)
            .map_err(|e| InputError(e.to_string()))?;
        let total: usize = set.families.values().map(Vec::len).sum::<usize>() * choices.len();
        let bar = progress_bar(total, "plans");
        let spec = problems_cli::BenchSpec {
            set: &set,
            choices: &choices,
            deadline,
            out_dir: self.out_dir.as_deref(),
        };
        let report = problems_cli::bench(&arm, &spec, |family, p, choice, run| {
            bar.set_message(format!(
                "{family} {} {}: {}",
                p.index,
                choice.name(),
                run.report.outcome
            ));
            bar.inc(1);
        })?;
        bar.finish_and_clear();
        if let Some(path) = &self.plot {
            problems_cli::plot(path, &report).map_err(|e| Failure::Failed(e.to_string()))?;
        }
        print_report(&report, self.json);
        Ok(())
    }
}

#[derive(Args)]
pub struct SeedsBench {
    /// The learned seeds (a `homearm seeds learn --out` file, or [[seed]] entries alike).
    #[arg(long)]
    seeds: PathBuf,
    /// Generated scenes (seeds seed .. seed + scenes): use others than the seeds were learned on.
    #[arg(long, default_value_t = 40)]
    scenes: u64,
    #[arg(long, default_value_t = 1001)]
    seed: u64,
    /// Targets per scene: the objects nearest the robot with an IK goal.
    #[arg(long, default_value_t = 3)]
    targets: usize,
    #[arg(long, default_value_t = 2000)]
    deadline_ms: u64,
    #[arg(long)]
    json: bool,
}

impl SeedsBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            seeds,
            scenes,
            seed,
            targets,
            deadline_ms,
            json,
        } = self;
        if scenes == 0 || targets == 0 {
            return Err(InputError("--scenes and --targets must be at least 1".into()).into());
        }
        let deadline = deadline_arg(deadline_ms)?;
        let mut loaded = homearm_cli::plan_cli::Loaded::new(&robot_cli::config_dir(cfg))?;
        let learned = homearm_cli::seeds_cli::load_seed_file(&seeds, &loaded)?;
        let bar = progress_bar(0, "problems");
        let report =
            homearm_cli::seeds_cli::bench(&mut loaded, learned, scenes, seed, targets, deadline, |i, n| {
                bar.set_length(n as u64);
                bar.set_position(i as u64);
            })?;
        bar.finish_and_clear();
        print_report(&report, json);
        Ok(())
    }
}
