//! One fleet run end to end: start the coordinator and the agents as OS processes (one per
//! robot, or K robots per process with `agents_per_process`), record the trace, apply the scripted faults at their ticks, stop everything, then rebuild,
//! check and report the executed run.
//!
//! Ports are ephemeral loopback ports and every file of the run (logs, statistics, the trace)
//! lives in the run's own directory, so runs can go in parallel.

use crate::faults::FaultSchedule;
use crate::process::{Binaries, ChildGuard};
use crate::progress::{Progress, Snapshot};
use crate::recorder::{Received, Recorder};
use crate::report::{self, Report, ReportInputs, Verdict};
use crate::stats::{AgentReadout, CoordinatorReadout, read_json};
use crate::stranger::Stranger;
use crate::topology::Network;
use crate::trace::{Executed, TraceEvent, TraceLine, TraceWriter, TrackedRobot, rebuild};
use nix::sys::signal::Signal;
use qfleet_agent::robots;
use qfleet_common::Pos;
use qfleet_common::checker::{self, CheckReport};
use qfleet_common::fleet::FleetName;
use qfleet_common::lifelong::ErrandRecord;
use qfleet_common::mapfile::to_movingai;
use qfleet_common::planner::config::{PlannerConfig, PlannerOverrides};
use qfleet_common::protocol::{FleetTiming, TimingFlags};
use qfleet_common::scenario::run::{FaultAction, FaultSection, Impairment};
use qfleet_common::scenario::{FleetPlanner, Scenario, Topology};
use qfleet_common::solution::Solution;
use qfleet_common::wire::{Mode, StateMsg};
use qfleet_net::clock::unix_ms_now as unix_ms;
use qfleet_net::secure::{FleetPolicy, Member};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

/// Set by the interrupt handler of the binary: the run stops, and the guards kill everything.
pub static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Where the robots come from: the scenario source every qfleet binary uses.
pub use qfleet_common::scenario::ScenarioSource as Source;

/// What to run; `None` fields fall back to the scenario's `[run]` section, then to defaults.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    pub tick_ms: Option<u64>,
    pub max_ticks: Option<u64>,
    pub silence_ms: Option<u64>,
    pub lead_ms: Option<u64>,
    pub planner: Option<FleetPlanner>,
    pub seed: Option<u64>,
    /// The fleet's region side in cells (0: off; default: `[run] region_size`, else
    /// [`qfleet_net::regions::DEFAULT_SIZE`]).
    pub region_size: Option<u32>,
    pub fleet: Option<String>,
    /// Replaces the scenario's `[[faults]]` when given.
    pub faults: Option<Vec<FaultSection>>,
    /// Directory for logs, statistics and the trace (default: a fresh one under the temp dir).
    pub work_dir: Option<PathBuf>,
    /// Draw the live progress bar (on a terminal).
    pub progress: bool,
    /// Binaries to run (default: next to the current executable, built if missing).
    pub binaries: Option<Binaries>,
    /// Secured mode: credentials are created in the run directory and every member runs over
    /// mutual TLS with the fleet's access-control policy.
    pub secure: bool,
    /// How the processes reach each other (default: the scenario's, else `auto`: see
    /// [`crate::topology::choose`]).
    pub topology: Option<Topology>,
    /// With a router topology: a `zenohd` to run as each router instead of the in-process ones.
    pub router_bin: Option<PathBuf>,
    /// Robots per agent process (`[run] agents_per_process`, default 1).
    pub agents_per_process: Option<usize>,
    /// Injected delay of every sample each fleet process receives: mean and jitter in ms.
    pub net_delay: Option<(u64, u64)>,
    /// Injected loss probability of every sample each fleet process receives.
    pub net_loss: Option<f64>,
    /// How much lower than the runner's the fleet processes' CPU priority is (`nice -n`;
    /// default [`DEFAULT_FLEET_NICE`]).
    pub fleet_nice: Option<i32>,
    /// The same for the coordinator (default [`DEFAULT_COORDINATOR_NICE`]).
    pub coordinator_nice: Option<i32>,
    /// A lifelong run of this many ticks (`[run] lifelong`): robots get their next errand on
    /// arrival, and the run ends at that tick.
    pub lifelong: Option<u64>,
    /// The errands of a lifelong run from this `.scen` file's goal column (default: the
    /// scenario's `[tasks]`, else random free cells seeded by the run's seed).
    pub tasks: Option<PathBuf>,
}

/// Default priority gap between the runner and its fleet (`nice -n 10` is a ninth of the CPU
/// weight per thread). The runner hosts the router and the recorder: a starved router holds
/// up every message of the fleet, and a starved recorder mis-measures the run and applies its
/// faults late. On a real deployment the router has a host of its own.
pub const DEFAULT_FLEET_NICE: i32 = 10;
/// Default priority gap between the runner and the coordinator: none. The whole fleet waits
/// on the coordinator's windows, heartbeats and state relay; a starved coordinator plans from
/// states ticks old, which its robots cannot follow, and at a hundred processes the fleet
/// crawled (37 of 100 robots arrived after a restart at the agents' priority, 100 of 100 in
/// each of four seeds at the runner's). On a real deployment it has a host of its own.
pub const DEFAULT_COORDINATOR_NICE: i32 = 0;
/// How long the fleet may take to reach tick 0.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long a stopping process may take to flush its statistics.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// The resolved settings of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings {
    pub fleet: String,
    /// Tick, lead and silence, handed to every process of the fleet alike (so the coordinator
    /// knows when its agents give up on it).
    pub timing: FleetTiming,
    /// The tick cap: `--max-ticks`, else `[run] max_ticks`, else [`instance_max_ticks`].
    pub max_ticks: u64,
    /// Where the tick cap came from, for the report.
    pub max_ticks_reason: String,
    pub planner: Option<FleetPlanner>,
    pub seed: u64,
    /// Robots per agent process: the robots, in scenario order, go K at a time into
    /// ceil(n / K) `qfleet-agent --robots` processes; 1 is one `--robot` process per robot.
    pub agents_per_process: usize,
    pub region_size: u32,
    /// Resolved: never [`Topology::Auto`].
    pub topology: Topology,
    /// Why the run uses that topology, for the report.
    pub topology_reason: String,
    /// The injected network impairment every fleet process applies to what it receives.
    pub impairment: Impairment,
    /// `--nice` of every agent process.
    pub fleet_nice: i32,
    /// `--nice` of the coordinator.
    pub coordinator_nice: i32,
    /// A lifelong run's ticks, and its errands' `.scen` file if not the scenario's.
    pub lifelong: Option<u64>,
    pub tasks: Option<PathBuf>,
}

impl RunSettings {
    fn resolve(opts: &RunOptions, scenario: &Scenario, faults: &[FaultSection]) -> Result<Self, String> {
        let run = &scenario.run;
        let flags = TimingFlags { tick_ms: opts.tick_ms, lead_ms: opts.lead_ms, silence_ms: opts.silence_ms };
        let timing = FleetTiming::resolve(Some(scenario), &flags).map_err(|e| e.to_string())?;
        let lifelong = opts.lifelong.or(run.lifelong);
        let (max_ticks, max_ticks_reason) = match (opts.max_ticks, run.max_ticks) {
            _ if lifelong.is_some() => (lifelong.unwrap_or_default(), "the lifelong run's ticks".to_string()),
            (Some(n), _) => (n, "--max-ticks".to_string()),
            (None, Some(n)) => (n, "[run] max_ticks".to_string()),
            (None, None) => instance_max_ticks(scenario, faults),
        };
        let agents_per_process =
            opts.agents_per_process.or(run.agents_per_process.map(std::num::NonZeroUsize::get)).unwrap_or(1);
        let agent_processes = scenario.robots.len().div_ceil(agents_per_process.max(1));
        let requested = opts.topology.or(run.topology).unwrap_or_default();
        let topology = crate::topology::choose(
            requested,
            scenario.robots.len(),
            agent_processes,
            opts.secure,
            opts.router_bin.is_some(),
        );
        Ok(RunSettings {
            fleet: opts
                .fleet
                .clone()
                .or_else(|| run.fleet.as_ref().map(|f| f.to_string()))
                .unwrap_or_else(unique_fleet_name),
            timing,
            max_ticks,
            max_ticks_reason,
            planner: opts.planner.or(run.planner),
            seed: opts.seed.or(run.seed).unwrap_or(1),
            agents_per_process,
            region_size: opts.region_size.or(run.region_size).unwrap_or(qfleet_net::regions::DEFAULT_SIZE),
            topology: topology.topology,
            topology_reason: topology.reason,
            impairment: Impairment {
                delay_ms: opts.net_delay.map(|d| d.0).or(run.net_delay_ms).unwrap_or(0),
                jitter_ms: opts.net_delay.map(|d| d.1).or(run.net_jitter_ms).unwrap_or(0),
                loss: opts.net_loss.or(run.net_loss).unwrap_or(0.0),
            },
            fleet_nice: opts.fleet_nice.unwrap_or(DEFAULT_FLEET_NICE),
            coordinator_nice: opts.coordinator_nice.unwrap_or(DEFAULT_COORDINATOR_NICE),
            lifelong,
            tasks: opts.tasks.clone(),
        })
    }

    /// The timing flags every fleet process gets: the same numbers for all (the agents take
    /// no lead).
    fn timing_args(&self, with_lead: bool) -> Vec<String> {
        let ms = |d: Duration| d.as_millis().to_string();
        let mut args =
            vec!["--tick-ms".into(), ms(self.timing.tick), "--silence-ms".into(), ms(self.timing.silence)];
        if with_lead {
            args.extend(["--lead-ms".into(), ms(self.timing.lead)]);
        }
        args
    }
}

/// The tick cap of a run that names none, and why: the simulator's settle bound on this map
/// ([`qfleet_sim::settle_ticks_for`]) after the last scripted fault and the last robot's
/// appearance, so that a big map gets the ticks its routes need and a stuck fleet still ends.
pub fn instance_max_ticks(scenario: &Scenario, faults: &[FaultSection]) -> (u64, String) {
    let settle = qfleet_sim::settle_ticks_for(&scenario.grid, &scenario.robots);
    let last_fault = faults.iter().map(|f| f.tick).max().unwrap_or(0);
    let last_start = scenario.robots.iter().map(|r| r.start_time).max().unwrap_or(0);
    let after = last_fault.max(last_start);
    let reason = match after {
        0 => format!("the instance: settle bound {settle}"),
        t => format!("the instance: settle bound {settle} after tick {t}"),
    };
    (after.saturating_add(settle), reason)
}

/// Remove what an earlier run left in `work_dir` (logs, statistics, trajectories, epoch
/// files, the trace). Agents append to their trajectory file, so that a restarted agent goes
/// on where it stopped; in a reused `--work-dir`, the earlier run's lines would mix into this
/// run's ground truth and show conflicts that never happened. An earlier run's epoch floor
/// would keep this run's agents from a coordinator started with an older `--epoch`.
fn clear_previous_run(work_dir: &Path) -> Result<(), String> {
    let entries = std::fs::read_dir(work_dir).map_err(|e| format!("{}: {e}", work_dir.display()))?;
    let mut removed = 0;
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        let ours = [".trajectory.jsonl", ".stats.json", ".log", ".epoch", ".epoch.tmp"]
            .iter()
            .any(|end| name.ends_with(end))
            || name == "trace.jsonl";
        if ours && path.is_file() {
            std::fs::remove_file(&path).map_err(|e| format!("cannot clear {}: {e}", path.display()))?;
            removed += 1;
        }
    }
    if removed > 0 {
        tracing::info!("{}: replaced {removed} files of an earlier run", work_dir.display());
    }
    Ok(())
}

/// Credentials for every member of this run's fleet, in `work_dir/credentials`.
fn create_credentials(
    scenario: &Scenario,
    settings: &RunSettings,
    work_dir: &Path,
) -> Result<PathBuf, String> {
    let dir = work_dir.join("credentials");
    let policy =
        FleetPolicy { fleet: settings.fleet.clone(), robots: scenario.robots.iter().map(|r| r.id).collect() };
    qfleet_net::credentials::create(&dir, &policy, &qfleet_net::credentials::default_names())
        .map_err(|e| e.to_string())?;
    Ok(dir)
}

/// A fleet name no other run on this machine uses.
fn unique_fleet_name() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    format!("run-{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed))
}

/// Everything a finished run produced.
pub struct RunOutcome {
    pub report: Report,
    pub settings: RunSettings,
    pub scenario: Scenario,
    pub trace: Vec<TraceLine>,
    pub executed: Executed,
    pub check: CheckReport,
    pub solution: Solution,
    /// Faults whose tick never came (the fleet finished first).
    pub unapplied: Vec<FaultSection>,
    pub work_dir: PathBuf,
    /// Why the run ended.
    pub ended: Ended,
    /// A lifelong run's errands as the robots did them, in id order (robots by index in the
    /// scenario).
    pub errands: Vec<ErrandRecord>,
}

/// Why the run loop stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ended {
    AllArrived,
    MaxTicks,
    TimedOut,
}

/// Runs one scenario. Errors are set-up failures (bad scenario, a binary that cannot start or
/// dies on its own); a fleet that does not finish is a report with `success: false`.
pub fn run(source: &Source, opts: &RunOptions) -> Result<RunOutcome, String> {
    let scenario = source.load().map_err(|e| e.to_string())?;
    // The coordinator and agents resolve the same settings; a bad value fails here, with its line.
    PlannerConfig::resolve(&scenario.planner, &PlannerOverrides::default()).map_err(|e| e.to_string())?;
    let faults = opts.faults.clone().unwrap_or_else(|| scenario.faults.clone());
    let settings = RunSettings::resolve(opts, &scenario, &faults)?;
    FleetName::new(settings.fleet.as_str()).map_err(|e| e.to_string())?;
    if settings.agents_per_process == 0 {
        return Err("--agents-per-process must be at least 1".into());
    }
    if opts.secure && settings.agents_per_process > 1 {
        return Err(format!(
            "the secured mode runs one agent process per robot (each robot holds its own certificate); \
             drop --secure or set --agents-per-process 1 (it is {})",
            settings.agents_per_process
        ));
    }
    let schedule = FaultSchedule::new(&faults);
    for id in schedule.robots() {
        if scenario.robot(id).is_none() {
            return Err(format!("fault names robot {id}, which is not in the scenario"));
        }
    }
    let work_dir = match &opts.work_dir {
        Some(dir) => dir.clone(),
        None => std::env::temp_dir().join(format!("qfleet-{}", settings.fleet)),
    };
    std::fs::create_dir_all(&work_dir).map_err(|e| format!("{}: {e}", work_dir.display()))?;
    clear_previous_run(&work_dir)?;
    let binaries = match &opts.binaries {
        Some(b) => b.clone(),
        None => Binaries::locate().map_err(|e| e.to_string())?,
    };
    if opts.secure && settings.topology != Topology::Mesh {
        return Err(format!(
            "--secure with the topology {} is not supported: a router would need its own \
             certificate, and the members' access control checks the last hop (the router), not the \
             sender; run a secured fleet as a mesh (--topology mesh)",
            settings.topology
        ));
    }
    Impairment::check_loss(settings.impairment.loss).map_err(|e| format!("[run] net_loss: {e}"))?;
    if opts.router_bin.is_some() && settings.topology.routers() == 0 {
        return Err("--router-bin needs --topology router or routers:K".into());
    }
    tracing::info!("topology {} ({})", settings.topology, settings.topology_reason);
    let network = Network::start(settings.topology, opts.router_bin.as_deref(), &work_dir)?;
    let credentials =
        if opts.secure { Some(create_credentials(&scenario, &settings, &work_dir)?) } else { None };
    let mut fleet = FleetProcesses::new(
        source.clone(),
        &scenario,
        settings.clone(),
        binaries,
        &work_dir,
        credentials,
        network,
    )?;
    let progress = Progress::new(&scenario.name, settings.max_ticks, opts.progress);
    let looped = fleet.drive(schedule, &progress);
    progress.finish();
    fleet.stop_all();
    let (trace, ended, unapplied) = looped?;
    let outcome = finish(scenario, settings, trace, ended, unapplied, &fleet, work_dir);
    if let Some(network) = fleet.network.take() {
        network.close();
    }
    outcome
}

/// The processes of a run and what the run loop knows about them.
struct FleetProcesses {
    source: Source,
    settings: RunSettings,
    binaries: Binaries,
    work_dir: PathBuf,
    /// `(id, start, start_time)` in scenario order.
    robots: Vec<(u32, Pos, u64)>,
    goals: BTreeMap<u32, Pos>,
    /// The endpoints, and the router of the router topology (closed after every process).
    network: Option<Network>,
    coordinators: Vec<ChildGuard>,
    /// The robots of each agent process, in scenario order, K at a time.
    groups: Vec<Vec<u32>>,
    /// The group (agent process) hosting each robot.
    group_of: BTreeMap<u32, usize>,
    /// The running (or last) process of each group.
    agents: BTreeMap<usize, AgentProcess>,
    /// Robots whose agent the runner killed (they stay where they are).
    dead: BTreeSet<u32>,
    /// Agent faults that stopped a process hosting several robots.
    process_faults: Vec<report::ProcessFault>,
    /// Stats files written by processes that were asked to stop.
    coordinator_stats: Vec<PathBuf>,
    agent_stats: Vec<PathBuf>,
    /// Each robot's trajectory file (`--trajectory-out`; one per robot, kept over restarts).
    trajectories: BTreeMap<u32, PathBuf>,
    clock_origin_ms: Option<u64>,
    /// Starts of each group's process so far.
    restarts: BTreeMap<usize, usize>,
    start: Instant,
    events: Receiver<Received>,
    recorder: Option<Recorder>,
    /// The credentials folder of a secured run (one sub-folder per member).
    credentials: Option<PathBuf>,
    /// The `forge` fault's session, once that fault was applied.
    stranger: Option<Stranger>,
}

/// One agent process and what it runs.
struct AgentProcess {
    guard: ChildGuard,
    log: PathBuf,
}

/// The robots of each agent process: `ids` in order, `per_process` at a time.
fn group_robots(ids: &[u32], per_process: usize) -> Vec<Vec<u32>> {
    ids.chunks(per_process.max(1)).map(<[u32]>::to_vec).collect()
}

/// `--robots` for a group: its ids as a comma list.
fn robots_arg(ids: &[u32]) -> String {
    ids.iter().map(ToString::to_string).collect::<Vec<_>>().join(",")
}

impl FleetProcesses {
    fn new(
        source: Source,
        scenario: &Scenario,
        settings: RunSettings,
        binaries: Binaries,
        work_dir: &Path,
        credentials: Option<PathBuf>,
        network: Network,
    ) -> Result<Self, String> {
        let (tx, rx) = mpsc::channel();
        let observer = credentials.as_ref().map(|dir| dir.join(Member::Observer.common_name()));
        let config = network.recorder_config(observer.as_deref())?;
        let recorder = Recorder::start(config, &settings.fleet, tx)?;
        let ids: Vec<u32> = scenario.robots.iter().map(|r| r.id).collect();
        let groups = group_robots(&ids, settings.agents_per_process);
        let group_of =
            groups.iter().enumerate().flat_map(|(g, ids)| ids.iter().map(move |&id| (id, g))).collect();
        Ok(FleetProcesses {
            source,
            settings,
            binaries,
            work_dir: work_dir.to_path_buf(),
            robots: scenario.robots.iter().map(|r| (r.id, r.start, r.start_time)).collect(),
            goals: scenario.robots.iter().map(|r| (r.id, r.goal)).collect(),
            network: Some(network),
            coordinators: Vec::new(),
            groups,
            group_of,
            agents: BTreeMap::new(),
            dead: BTreeSet::new(),
            process_faults: Vec::new(),
            coordinator_stats: Vec::new(),
            agent_stats: Vec::new(),
            trajectories: BTreeMap::new(),
            clock_origin_ms: None,
            restarts: BTreeMap::new(),
            start: Instant::now(),
            events: rx,
            recorder: Some(recorder),
            credentials,
            stranger: None,
        })
    }

    /// `--secure DIR` for `member` in a secured run; nothing otherwise.
    fn secure_args(&self, member: &Member) -> Vec<String> {
        match &self.credentials {
            Some(dir) => vec!["--secure".into(), dir.join(member.common_name()).display().to_string()],
            None => Vec::new(),
        }
    }

    /// The run's network (taken only after the run, to close it).
    fn network_ref(&self) -> &Network {
        match &self.network {
            Some(network) => network,
            None => unreachable!("the network is taken only after the run"),
        }
    }

    /// `--nice N` for a fleet process `nice` below the runner's priority.
    fn priority_args(nice: i32) -> Vec<String> {
        match nice {
            0 => Vec::new(),
            n => vec!["--nice".into(), n.to_string()],
        }
    }

    /// `--net-delay-ms` and `--net-loss` for every fleet process when the run injects them (each
    /// process seeds its draws from the run's `--seed` and its robot id).
    fn impairment_args(&self) -> Vec<String> {
        let imp = &self.settings.impairment;
        if imp.is_none() {
            return Vec::new();
        }
        vec![
            "--net-delay-ms".into(),
            format!("{},{}", imp.delay_ms, imp.jitter_ms),
            "--net-loss".into(),
            imp.loss.to_string(),
        ]
    }

    fn ms_since_start(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64() * 1000.0
    }

    /// Robots the coordinator must see before tick 0: the live ones that appear at tick 0
    /// (a robot with a later `start_time` only publishes once it appears).
    fn expected_at_start(&self) -> usize {
        self.robots.iter().filter(|r| r.2 == 0 && !self.dead.contains(&r.0)).count()
    }

    fn start_coordinator(&mut self) -> Result<(), String> {
        let n = self.coordinators.len();
        let stats = self.work_dir.join(format!("coordinator-{n}.stats.json"));
        let mut args = vec!["serve".to_string()];
        args.extend(self.source.to_args());
        args.extend([
            "--fleet".into(),
            self.settings.fleet.clone(),
            "--seed".into(),
            self.settings.seed.to_string(),
            "--expect".into(),
            self.expected_at_start().to_string(),
            "--epoch".into(),
            unix_ms().to_string(),
            "--stats-out".into(),
            stats.display().to_string(),
        ]);
        args.extend(self.settings.timing_args(true));
        args.extend(self.network_ref().coordinator_args());
        args.extend(self.impairment_args());
        args.extend(Self::priority_args(self.settings.coordinator_nice));
        args.extend(self.secure_args(&Member::Coordinator));
        if let Some(planner) = &self.settings.planner {
            args.extend(["--window-planner".into(), planner.to_string()]);
        }
        if self.settings.lifelong.is_some() {
            args.push("--lifelong".into());
            if let Some(tasks) = &self.settings.tasks {
                args.extend(["--tasks".into(), tasks.display().to_string()]);
            }
        }
        let log = self.work_dir.join(format!("coordinator-{n}.log"));
        let child = ChildGuard::spawn(&format!("coordinator-{n}"), &self.binaries.coordinator, &args, &log)
            .map_err(|e| e.to_string())?;
        self.coordinators.push(child);
        self.coordinator_stats.push(stats);
        Ok(())
    }

    /// Starts the agent process of group `g`: from the scenario, or (on a restart) with each
    /// robot at its `resume_at` cell. A group of one robot is a `--robot ID` process (named
    /// `agent-{id}`); a larger one a `--robots` process (`agent-group-{g}`) whose per-robot
    /// files come from `{id}` templates.
    fn start_group(&mut self, g: usize, resume_at: Option<&BTreeMap<u32, Pos>>) -> Result<(), String> {
        let ids = self.groups.get(g).cloned().ok_or_else(|| format!("no agent group {g}"))?;
        let run = self.restarts.entry(g).or_insert(0);
        let suffix = if *run == 0 { String::new() } else { format!("-{run}") };
        *run += 1;
        let single = match ids.as_slice() {
            [id] => Some(*id),
            _ => None,
        };
        // A restarted agent reads the same scenario (it must know the whole fleet to keep clear
        // of peers it has not heard from yet) and resumes where its robots stopped.
        let mut args = self.source.to_args();
        match single {
            Some(id) => args.extend(["--robot".into(), id.to_string()]),
            None => args.extend(["--robots".into(), robots_arg(&ids)]),
        }
        for (id, pos) in resume_at.into_iter().flatten() {
            let cell = format!("{},{}", pos.x, pos.y);
            args.extend(["--resume-at".into(), if single.is_some() { cell } else { format!("{id}:{cell}") }]);
        }
        let id_part = single.map_or_else(|| robots::ID_PLACEHOLDER.to_string(), |id| id.to_string());
        let stats = self.work_dir.join(format!("agent-{id_part}{suffix}.stats.json"));
        args.extend([
            "--fleet".into(),
            self.settings.fleet.clone(),
            "--seed".into(),
            self.settings.seed.to_string(),
            "--region-size".into(),
            self.settings.region_size.to_string(),
            "--stats-out".into(),
            stats.display().to_string(),
        ]);
        let trajectory = self.work_dir.join(format!("agent-{id_part}.trajectory.jsonl"));
        args.extend(["--trajectory-out".into(), trajectory.display().to_string()]);
        // Kept over restarts, as the trajectory: a restarted agent takes no epoch older than
        // one its robot took before (one file per robot, `{id}` in a group's template).
        let epoch_file = self.work_dir.join(format!("agent-{id_part}.epoch"));
        args.extend(["--epoch-file".into(), epoch_file.display().to_string()]);
        for &id in &ids {
            let per_robot = |path: &Path| {
                PathBuf::from(path.display().to_string().replace(robots::ID_PLACEHOLDER, &id.to_string()))
            };
            self.trajectories.insert(id, per_robot(&trajectory));
            self.agent_stats.push(per_robot(&stats));
        }
        if let Some(id) = single {
            args.extend(self.secure_args(&Member::Robot(id)));
        }
        args.extend(self.network_ref().agent_args(g));
        args.extend(self.impairment_args());
        args.extend(Self::priority_args(self.settings.fleet_nice));
        args.extend(self.settings.timing_args(false));
        if let Some(origin) = self.clock_origin_ms {
            args.extend(["--clock-origin-ms".into(), origin.to_string()]);
        }
        let name = single.map_or_else(|| format!("agent-group-{g}"), |id| format!("agent-{id}"));
        let log = self.work_dir.join(format!("{name}{suffix}.log"));
        let guard = ChildGuard::spawn(&name, &self.binaries.agent, &args, &log).map_err(|e| e.to_string())?;
        self.agents.insert(g, AgentProcess { guard, log });
        Ok(())
    }

    /// Robot `id`'s start cell in the scenario.
    fn start_of(&self, id: u32) -> Pos {
        self.robots.iter().find(|r| r.0 == id).map_or(Pos::new(0, 0), |r| r.1)
    }

    /// Starts the fleet, then loops until every live robot arrived, the tick limit, or the
    /// wall-clock limit; returns the trace.
    fn drive(
        &mut self,
        mut schedule: FaultSchedule,
        progress: &Progress,
    ) -> Result<(Vec<TraceLine>, Ended, Vec<FaultSection>), String> {
        let mut trace = Vec::new();
        let trace_path = self.work_dir.join("trace.jsonl");
        let file =
            std::fs::File::create(&trace_path).map_err(|e| format!("{}: {e}", trace_path.display()))?;
        let mut writer = TraceWriter::new(file);
        let mut live = LiveView::default();
        if schedule.no_coordinator() {
            // Tick 0 a little after every agent had time to start and connect.
            let warmup = 1500 + 50 * self.robots.len() as u64;
            self.clock_origin_ms = Some(unix_ms() + warmup);
            let fault = TraceLine {
                t_ms: 0.0,
                event: TraceEvent::Fault {
                    action: FaultAction::NoCoordinator.to_string(),
                    tick: 0,
                    unix_ms: Some(unix_ms()),
                },
            };
            writer.write(&fault).map_err(|e| e.to_string())?;
            trace.push(fault);
        } else {
            self.start_coordinator()?;
        }
        self.write_map_file()?;
        for g in 0..self.groups.len() {
            self.start_group(g, None)?;
        }
        let startup_deadline = Instant::now() + STARTUP_TIMEOUT;
        let run_limit =
            Duration::from_millis(self.settings.timing.tick_ms() * (self.settings.max_ticks + 20));
        let mut run_deadline: Option<Instant> = None;
        let mut last_health_check = Instant::now();
        let ended = loop {
            if INTERRUPTED.load(Ordering::Relaxed) {
                return Err("interrupted".into());
            }
            for (at, event) in self.poll_events() {
                live.observe(at, &event, self.settings.timing.tick_ms());
                let line = TraceLine { t_ms: self.ms_since_start(at), event };
                writer.write(&line).map_err(|e| format!("{}: {e}", trace_path.display()))?;
                trace.push(line);
            }
            let tick = self.current_tick(&live);
            if let Some(tick) = tick {
                run_deadline.get_or_insert_with(|| Instant::now() + run_limit);
                for fault in schedule.take_due(tick) {
                    let line = self.apply(&fault, &live)?;
                    writer.write(&line).map_err(|e| e.to_string())?;
                    live.last_fault = Some(fault.to_string());
                    trace.push(line);
                }
                if let Some(stranger) = &mut self.stranger {
                    let cells = live.latest.iter().map(|(&id, s)| (id, s.pos)).collect();
                    stranger.forge(tick, &cells);
                }
                let live_ids: Vec<u32> =
                    self.goals.keys().filter(|id| !self.dead.contains(id)).copied().collect();
                if self.settings.lifelong.is_none() && live.finished(&live_ids, tick) {
                    break Ended::AllArrived;
                }
                if tick >= self.settings.max_ticks {
                    break Ended::MaxTicks;
                }
            }
            let now = Instant::now();
            if run_deadline.map_or(now > startup_deadline, |d| now > d) {
                tracing::warn!("run timed out (tick {tick:?})");
                break Ended::TimedOut;
            }
            if now - last_health_check > Duration::from_millis(200) {
                last_health_check = now;
                self.check_health()?;
            }
            progress.update(&live.snapshot(tick.unwrap_or(0), self.robots.len()));
        };
        writer.flush().map_err(|e| e.to_string())?;
        Ok((trace, ended, schedule.pending().to_vec()))
    }

    fn poll_events(&self) -> Vec<Received> {
        let mut out = Vec::new();
        if let Ok(first) = self.events.recv_timeout(Duration::from_millis(5)) {
            out.push(first);
            out.extend(self.events.try_iter());
        }
        out
    }

    /// The fleet's tick: the coordinator's heartbeats and the agents' states, or the shared
    /// clock origin when there is no coordinator. `None` before tick 0.
    fn current_tick(&self, live: &LiveView) -> Option<u64> {
        match self.clock_origin_ms {
            Some(origin) => unix_ms().checked_sub(origin).map(|ms| ms / self.settings.timing.tick_ms()),
            None => live.tick_at(Instant::now(), self.settings.timing.tick_ms()),
        }
    }

    fn write_map_file(&self) -> Result<(), String> {
        let scenario = self.source.load().map_err(|e| e.to_string())?;
        let path = self.work_dir.join("map.map");
        std::fs::write(&path, to_movingai(&scenario.grid)).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// A process the runner did not stop that exited is a set-up failure: report its log.
    fn check_health(&mut self) -> Result<(), String> {
        let mut failed = Vec::new();
        if let Some(c) = self.coordinators.last_mut()
            && !c.is_stopped_by_us()
            && !c.is_running()
        {
            failed.push((c.name().to_string(), self.work_dir.join(format!("{}.log", c.name()))));
        }
        for (g, agent) in &mut self.agents {
            let alive = self.groups.get(*g).is_some_and(|ids| ids.iter().any(|id| !self.dead.contains(id)));
            if alive && !agent.guard.is_running() {
                failed.push((agent.guard.name().to_string(), agent.log.clone()));
            }
        }
        let work_dir = self.work_dir.clone();
        if let Some(router) = self.network.as_mut().and_then(|n| n.failed_router(&work_dir)) {
            failed.push(router);
        }
        match failed.first() {
            None => Ok(()),
            Some((name, log)) => {
                Err(format!("{name} exited on its own; last lines of {}:\n{}", log.display(), tail(log, 15)))
            }
        }
    }

    /// Applies one fault and returns its trace line (stamped just before the signal is sent).
    fn apply(&mut self, fault: &FaultSection, live: &LiveView) -> Result<TraceLine, String> {
        // Stamped before the signal: reaping a killed process takes a moment, and an agent may
        // already have reacted (and been recorded) by the time `kill` returns.
        let (at, at_unix) = (Instant::now(), unix_ms());
        tracing::info!("tick {:?}: {fault}", self.current_tick(live));
        match fault.action {
            FaultAction::KillCoordinator => self.signal_coordinator(Signal::SIGKILL),
            FaultAction::FreezeCoordinator => self.signal_coordinator(Signal::SIGSTOP),
            FaultAction::ResumeCoordinator => self.signal_coordinator(Signal::SIGCONT),
            FaultAction::RestartCoordinator => {
                if let Some(old) = self.coordinators.last_mut() {
                    old.kill();
                }
                self.start_coordinator()?;
            }
            FaultAction::KillAgent(id) => {
                let g = self.kill_group_of(id, fault);
                for robot in self.groups.get(g).cloned().unwrap_or_default() {
                    self.dead.insert(robot);
                }
            }
            FaultAction::RestartAgent(id) => {
                let g = self.kill_group_of(id, fault);
                let ids = self.groups.get(g).cloned().unwrap_or_default();
                let cells: BTreeMap<u32, Pos> = ids
                    .iter()
                    .map(|&r| {
                        let at = live.latest.get(&r).map(|s| Pos::new(s.pos[0], s.pos[1]));
                        (r, at.unwrap_or_else(|| self.start_of(r)))
                    })
                    .collect();
                for robot in &ids {
                    self.dead.remove(robot);
                }
                self.start_group(g, Some(&cells))?;
            }
            FaultAction::FreezeAgent(id) => self.signal_agent(id, Signal::SIGSTOP),
            FaultAction::ResumeAgent(id) => self.signal_agent(id, Signal::SIGCONT),
            FaultAction::NoCoordinator => {}
            FaultAction::Forge => {
                if self.stranger.is_none() {
                    let endpoints = self.network_ref().entry_points();
                    self.stranger = Some(Stranger::join(&endpoints, &self.settings.fleet)?);
                }
            }
        }
        Ok(TraceLine {
            t_ms: self.ms_since_start(at),
            event: TraceEvent::Fault {
                action: fault.action.to_string(),
                tick: fault.tick,
                unix_ms: Some(at_unix),
            },
        })
    }

    /// Kills the agent process hosting robot `id` (with every robot it runs) and returns its
    /// group; a process of several robots is recorded in `process_faults`.
    fn kill_group_of(&mut self, id: u32, fault: &FaultSection) -> usize {
        let g = self.group_of.get(&id).copied().unwrap_or(0);
        if let Some(agent) = self.agents.get_mut(&g) {
            agent.guard.kill();
        }
        let stopped = self.groups.get(g).cloned().unwrap_or_default();
        if stopped.len() > 1 {
            tracing::info!("{fault}: robot {id}'s agent process also ran robots {stopped:?}");
            self.process_faults.push(report::ProcessFault { fault: fault.to_string(), robot: id, stopped });
        }
        g
    }

    fn signal_agent(&mut self, id: u32, signal: Signal) {
        let g = self.group_of.get(&id).copied().unwrap_or(0);
        match self.agents.get_mut(&g) {
            Some(agent) if !self.dead.contains(&id) => agent.guard.signal(signal),
            _ => tracing::warn!("no running agent {id} to send {signal} to"),
        }
    }

    fn signal_coordinator(&mut self, signal: Signal) {
        match self.coordinators.last_mut() {
            Some(c) => {
                if signal == Signal::SIGKILL {
                    c.kill();
                } else {
                    c.signal(signal);
                }
            }
            None => tracing::warn!("no coordinator to send {signal} to"),
        }
    }

    /// Asks every process to stop (so it flushes its statistics), waits, kills stragglers.
    fn stop_all(&mut self) {
        let agents = self.agents.values_mut().map(|a| &mut a.guard);
        for child in agents.chain(self.coordinators.iter_mut()) {
            child.request_stop();
        }
        let deadline = Instant::now() + STOP_GRACE;
        let agents = self.agents.values_mut().map(|a| &mut a.guard);
        for child in agents.chain(self.coordinators.iter_mut()) {
            child.wait_until(deadline);
        }
        if let Some(recorder) = self.recorder.take() {
            recorder.close();
        }
    }
}

/// The last `n` lines of a log file.
fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// What the run loop knows of the fleet right now.
#[derive(Default)]
struct LiveView {
    latest: BTreeMap<u32, StateMsg>,
    /// The latest tick heard of.
    tick: Option<u64>,
    /// The earliest start of tick 0 a heartbeat implies (its arrival less its tick's worth of
    /// ticks): a message only comes late, never early, so the least implied start is the
    /// closest to the coordinator's clock. The runner's own session shares the machine with
    /// the fleet and may hear it seconds late; the faults go by this clock, not by the last
    /// tick heard, so a restart scripted ten ticks after a kill comes ten ticks after it.
    origin: Option<Instant>,
    last_fault: Option<String>,
    /// First tick at which every live robot was at its goal.
    all_at_goal_since: Option<u64>,
}

/// Ticks every robot must stay at its goal before a run whose agents do not all report
/// `arrived` (agents in fallback report `fallback` at their goal) counts as finished.
const SETTLE_TICKS: u64 = 3;

impl LiveView {
    fn observe(&mut self, at: Instant, event: &TraceEvent, tick_ms: u64) {
        match event {
            TraceEvent::Heartbeat(hb) => {
                self.tick = Some(self.tick.map_or(hb.tick, |t| t.max(hb.tick)));
                let implied = at.checked_sub(Duration::from_millis(tick_ms.saturating_mul(hb.tick)));
                if let Some(start) = implied {
                    self.origin = Some(self.origin.map_or(start, |o| o.min(start)));
                }
            }
            TraceEvent::State(s) => {
                if s.tick > 0 {
                    self.tick = Some(self.tick.map_or(s.tick, |t| t.max(s.tick)));
                }
                self.latest.insert(s.robot, s.clone());
            }
            _ => {}
        }
    }

    /// The fleet's tick at `now`: by the clock the heartbeats imply, and never before the latest
    /// tick heard.
    fn tick_at(&self, now: Instant, tick_ms: u64) -> Option<u64> {
        let by_clock =
            self.origin.map(|o| (now.saturating_duration_since(o).as_millis() as u64) / tick_ms.max(1));
        // `None` orders before any tick, so this is the later of the two that are known.
        self.tick.max(by_clock)
    }

    /// Every robot reports `arrived`, or (agents in fallback keep reporting `fallback` at their
    /// goal) every robot has been at its goal for [`SETTLE_TICKS`] ticks.
    fn finished(&mut self, ids: &[u32], tick: u64) -> bool {
        let state = |id: &u32| self.latest.get(id);
        let at_goal = ids.iter().all(|id| state(id).is_some_and(|s| s.pos == s.goal));
        let arrived =
            ids.iter().all(|id| state(id).is_some_and(|s| s.mode == Mode::Arrived && s.pos == s.goal));
        if !at_goal {
            self.all_at_goal_since = None;
            return false;
        }
        let since = *self.all_at_goal_since.get_or_insert(tick);
        arrived || tick >= since + SETTLE_TICKS
    }

    fn snapshot(&self, tick: u64, agents: usize) -> Snapshot {
        Snapshot {
            tick,
            arrived: self.latest.values().filter(|s| s.mode == Mode::Arrived).count(),
            agents,
            in_fallback: self.latest.values().filter(|s| s.mode == Mode::Fallback).count(),
            last_fault: self.last_fault.clone(),
        }
    }
}

/// Rebuilds, checks and reports the recorded run.
fn finish(
    scenario: Scenario,
    settings: RunSettings,
    trace: Vec<TraceLine>,
    ended: Ended,
    unapplied: Vec<FaultSection>,
    fleet: &FleetProcesses,
    work_dir: PathBuf,
) -> Result<RunOutcome, String> {
    if !unapplied.is_empty() {
        let list: Vec<String> = unapplied.iter().map(ToString::to_string).collect();
        tracing::warn!("the run ended before these faults were due: {}", list.join(", "));
    }
    let robots: Vec<TrackedRobot> =
        scenario.robots.iter().map(|r| TrackedRobot { id: r.id, start: r.start }).collect();
    let (states, source) = ground_truth(&trace, &fleet.trajectories, &robots);
    let executed = rebuild(&states, &robots);
    if executed.gaps > 0 {
        tracing::warn!(
            "{} robot-ticks have no recorded state ({source}); the previous cell was assumed",
            executed.gaps
        );
    }
    let (starts, goals) = (scenario.starts(), scenario.goals());
    let check = match settings.lifelong {
        // A lifelong fleet's goals are wherever its robots are when the run ends.
        Some(_) => {
            let finals: Vec<Pos> =
                executed.paths.iter().zip(&starts).map(|(p, &s)| p.last().copied().unwrap_or(s)).collect();
            checker::check(&scenario.grid, &starts, &finals, &executed.paths)
        }
        None => checker::check(&scenario.grid, &starts, &goals, &executed.paths),
    };
    let verdict = verdict(&check);
    let coordinators: Vec<CoordinatorReadout> = fleet
        .coordinator_stats
        .iter()
        .filter_map(|p| read_json(p))
        .map(|v| CoordinatorReadout::from_json(&v))
        .collect();
    let agents: Vec<AgentReadout> =
        fleet.agent_stats.iter().filter_map(|p| read_json(p)).map(|v| AgentReadout::from_json(&v)).collect();
    let mut report = report::compute(&ReportInputs {
        trace: &trace,
        executed: &executed,
        goals: &goals,
        verdict: &verdict,
        coordinators: &coordinators,
        agents: &agents,
    });
    report.secure = fleet.credentials.is_some();
    report.processes = report::ProcessesReport {
        agent_processes: fleet.groups.len(),
        agents_per_process: settings.agents_per_process,
        process_faults: fleet.process_faults.clone(),
    };
    report.traffic.region_size = settings.region_size;
    report.topology = settings.topology.to_string();
    report.topology_reason = settings.topology_reason.clone();
    report.max_ticks = settings.max_ticks;
    report.max_ticks_reason = settings.max_ticks_reason.clone();
    report.fleet_nice = settings.fleet_nice;
    report.coordinator_nice = settings.coordinator_nice;
    let imp = settings.impairment;
    report.network = report::NetworkReport {
        delay_ms: imp.delay_ms,
        jitter_ms: imp.jitter_ms,
        loss: imp.loss,
        samples_dropped: coordinators.iter().map(|c| c.net_dropped).sum::<u64>()
            + agents.iter().map(|a| a.net_dropped).sum::<u64>(),
        samples_delayed: coordinators.iter().map(|c| c.net_delayed).sum::<u64>()
            + agents.iter().map(|a| a.net_delayed).sum::<u64>(),
    };
    report.trajectories = report::TrajectoriesReport {
        source: source.to_string(),
        missed_ticks: executed.gaps,
        missed_ticks_by_robot: robots
            .iter()
            .zip(&executed.missed_ticks)
            .filter(|(_, n)| **n > 0)
            .map(|(r, &n)| (r.id, n))
            .collect(),
    };
    report.stranger = fleet.stranger.as_ref().map(Stranger::report);
    let mut errands = Vec::new();
    if let Some(ticks) = settings.lifelong {
        let held = coordinators.last().map_or(&[][..], |c| &c.errands_held[..]);
        let (lifelong, records) = lifelong_errands(&scenario, &trace, &states, &executed, ticks, held);
        report.success = verdict.violations.is_empty() && lifelong.errand_violation.is_none();
        report.lifelong = Some(lifelong);
        errands = records;
    }
    let mut solution =
        Solution::new(&scenario.map_label(), "qfleet-fleet", starts, goals, executed.paths.clone());
    solution.solved = report.success;
    solution.seed = Some(settings.seed);
    Ok(RunOutcome {
        report,
        settings,
        scenario,
        trace,
        executed,
        check,
        solution,
        unapplied,
        work_dir,
        ended,
        errands,
    })
}

/// A lifelong run's errands over its first `ticks` ticks, from the robots' states, checked
/// against the executed trajectories; an errand taken or done after that tick does not count.
/// `held`: the ids the last coordinator still held when it stopped; the faults come from `trace`.
fn lifelong_errands(
    scenario: &Scenario,
    trace: &[TraceLine],
    states: &[TraceLine],
    executed: &Executed,
    ticks: u64,
    held: &[u64],
) -> (crate::errands::LifelongReport, Vec<ErrandRecord>) {
    let ids: Vec<u32> = scenario.robots.iter().map(|r| r.id).collect();
    let faults: Vec<(String, u64)> = trace
        .iter()
        .filter_map(|l| match &l.event {
            TraceEvent::Fault { action, tick, .. } => Some((action.clone(), *tick)),
            _ => None,
        })
        .collect();
    let msgs: Vec<StateMsg> = states
        .iter()
        .filter_map(|l| match &l.event {
            TraceEvent::State(s) if s.tick <= ticks => Some(s.clone()),
            _ => None,
        })
        .collect();
    let paths: Vec<Vec<Pos>> =
        executed.paths.iter().map(|p| p.iter().take(ticks as usize + 1).copied().collect()).collect();
    match crate::errands::from_states(&scenario.grid, &ids, &scenario.starts(), &msgs) {
        Ok(records) => (crate::errands::report(&ids, &paths, &records, ticks, held, &faults), records),
        Err(violation) => {
            let report = crate::errands::LifelongReport {
                ticks,
                errand_violation: Some(violation),
                ..Default::default()
            };
            (report, Vec::new())
        }
    }
}

/// The states the executed run is rebuilt from: each robot's own trajectory file where its
/// agent wrote one (what the robot did, whatever the network lost), else the states the runner
/// received for it; and which of the two it was (`agents`, `trace` or `mixed`). A line that does
/// not parse (the last one of an agent killed while writing) is skipped.
fn ground_truth(
    trace: &[TraceLine],
    files: &BTreeMap<u32, PathBuf>,
    robots: &[TrackedRobot],
) -> (Vec<TraceLine>, &'static str) {
    let mut lines = Vec::new();
    let mut from_files = BTreeSet::new();
    for robot in robots {
        let Some(text) = files.get(&robot.id).and_then(|p| std::fs::read(p).ok()) else { continue };
        let states: Vec<StateMsg> = text
            .split(|&b| b == b'\n')
            .filter(|l| !l.is_empty())
            .filter_map(|l| {
                qfleet_common::wire::decode::<StateMsg>(l, qfleet_common::wire::Encoding::Json).ok()
            })
            .filter(|s| s.robot == robot.id)
            .collect();
        if states.is_empty() {
            continue;
        }
        from_files.insert(robot.id);
        lines.extend(states.into_iter().map(|s| TraceLine { t_ms: 0.0, event: TraceEvent::State(s) }));
    }
    lines.extend(
        trace
            .iter()
            .filter(|l| match &l.event {
                TraceEvent::State(s) => !from_files.contains(&s.robot),
                _ => false,
            })
            .cloned(),
    );
    let source = match from_files.len() {
        0 => "trace",
        n if n == robots.len() => "agents",
        _ => "mixed",
    };
    (lines, source)
}

/// The checker's report in the report module's terms.
fn verdict(check: &CheckReport) -> Verdict {
    let violations = check.violations.clone();
    let m = check.metrics.unwrap_or_default();
    Verdict { violations, soc: m.soc as usize, makespan: m.makespan as usize, soc_lb: m.soc_lb as usize }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::wire::{HeartbeatMsg, WIRE_VERSION};

    #[test]
    fn a_reused_run_directory_loses_the_earlier_runs_files_and_keeps_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let earlier = ["agent-3.trajectory.jsonl", "agent-3.stats.json", "agent-3.log", "trace.jsonl"];
        for name in earlier.iter().chain(&["notes.txt", "map.map"]) {
            std::fs::write(dir.path().join(name), "x").unwrap();
        }
        std::fs::create_dir(dir.path().join("credentials")).unwrap();
        clear_previous_run(dir.path()).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["credentials", "map.map", "notes.txt"]);
    }

    fn movingai(map: &str, scen: &str, agents: usize) -> Scenario {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/mapf");
        let source = Source::MovingAi { map: data.join(map), scen: data.join(scen), agents };
        source.load().unwrap()
    }

    /// Without a cap given, a run gets the simulator's settle bound after its last fault: 400
    /// ticks on a small map, more where the routes are long.
    #[test]
    fn the_tick_cap_follows_the_instance_unless_one_is_given() {
        let small = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 10);
        assert_eq!(instance_max_ticks(&small, &[]).0, qfleet_sim::SETTLE_TICKS);
        let kill = FaultSection { action: FaultAction::KillCoordinator, tick: 30 };
        let (cap, why) = instance_max_ticks(&small, std::slice::from_ref(&kill));
        assert_eq!(cap, qfleet_sim::SETTLE_TICKS + 30);
        assert!(why.contains("after tick 30"), "{why}");
        let warehouse = movingai("warehouse-10-20-10-2-1.map", "warehouse-10-20-10-2-1-even-1.scen", 450);
        let (cap, _) = instance_max_ticks(&warehouse, &[]);
        assert!(cap > qfleet_sim::SETTLE_TICKS, "the warehouse's long routes get more ticks: {cap}");
        assert_eq!(cap, qfleet_sim::settle_ticks_for(&warehouse.grid, &warehouse.robots));
        let given = RunOptions { max_ticks: Some(77), ..RunOptions::default() };
        let settings = RunSettings::resolve(&given, &warehouse, &[]).expect("valid settings");
        assert_eq!((settings.max_ticks, settings.max_ticks_reason.as_str()), (77, "--max-ticks"));
        // 450 robots: the router, in 450 processes or in nine of 50.
        let hosted = RunOptions { agents_per_process: Some(50), ..RunOptions::default() };
        assert_eq!(
            RunSettings::resolve(&hosted, &warehouse, &[]).expect("valid settings").topology,
            Topology::Router
        );
        assert_eq!(
            RunSettings::resolve(&RunOptions::default(), &warehouse, &[]).expect("valid settings").topology,
            Topology::Router
        );
    }

    fn heartbeat(tick: u64) -> TraceEvent {
        TraceEvent::Heartbeat(HeartbeatMsg {
            v: WIRE_VERSION,
            tick,
            epoch: 1,
            robots: 1,
            coordinator: "c".into(),
        })
    }

    /// Heard late, heartbeats still give the fleet's clock: the least delayed one sets it, and
    /// the tick runs on between heartbeats, so faults come at their ticks however late the
    /// runner hears the fleet.
    #[test]
    fn the_fleets_tick_comes_from_the_least_delayed_heartbeat() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut live = LiveView::default();
        assert_eq!(live.tick_at(t0, 100), None);
        // Tick 5's heartbeat heard 2 s late: alone, it says tick 5; then tick 10's heard on
        // time (tick 0 began at t0) puts the clock right.
        live.observe(t0 + ms(2_500), &heartbeat(5), 100);
        assert_eq!(live.tick_at(t0 + ms(2_500), 100), Some(5));
        live.observe(t0 + ms(1_000), &heartbeat(10), 100);
        assert_eq!(live.tick_at(t0 + ms(2_500), 100), Some(25));
        // Seconds with nothing heard: the clock runs on.
        assert_eq!(live.tick_at(t0 + ms(4_050), 100), Some(40));
        // A state of a later tick than the clock says (a clock read late) counts too.
        live.tick = Some(60);
        assert_eq!(live.tick_at(t0 + ms(4_050), 100), Some(60));
    }
}
