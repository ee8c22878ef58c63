//! The run report: what `qfleet-scenario run` writes as JSON and prints as a table, computed
//! from the trace, the checker's verdict on the executed trajectories, and the statistics the
//! coordinator and agents flush on exit.
//!
//! Latencies (detection, rejoin) are measured on the runner's clock, from the moment it sent a
//! fault signal to the moment it received an agent's state showing the reaction.

use crate::stats::{AgentReadout, CoordinatorReadout};
use crate::trace::{Executed, TraceEvent, TraceLine};
use qfleet_common::Pos;
use qfleet_common::checker::{Violation, ViolationKind};
use qfleet_common::scenario::run::FaultAction;
pub use qfleet_common::stats::percentile;
use qfleet_common::wire::Mode;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The report of one run; the JSON keys are the documented interface.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Every robot arrived and the executed trajectories have no violation at all.
    pub success: bool,
    pub agents: usize,
    pub arrived: usize,
    pub makespan: usize,
    pub soc: usize,
    pub soc_lb: usize,
    pub conflicts: Conflicts,
    pub fallback: FallbackReport,
    pub windows: WindowsReport,
    pub messages: MessagesReport,
    pub stalls: u64,
    /// Ticks agents did not execute in time (a loaded machine, or a frozen process catching
    /// up): the robot waited instead, from the agents' statistics.
    #[serde(default)]
    pub late_ticks: u64,
    /// Ticks whose step waited into the tick for a peer's late state instead of being lost,
    /// from the agents' statistics.
    #[serde(default)]
    pub news_waits: u64,
    /// Agents frozen by `freeze-agent` faults, and for how many ticks each.
    #[serde(default)]
    pub freezes: FreezesReport,
    /// The injected network impairment and what it did.
    #[serde(default)]
    pub network: NetworkReport,
    /// The run's members authenticated each other over mutual TLS under the access policy.
    #[serde(default)]
    pub secure: bool,
    /// How the fleet's processes reached each other: `mesh` (Zenoh peers), `router` (Zenoh
    /// clients of the run's router) or `routers:K` (clients of K linked routers).
    #[serde(default)]
    pub topology: String,
    /// Why: `as given`, or what `auto` went by.
    #[serde(default)]
    pub topology_reason: String,
    /// The run's tick cap.
    #[serde(default)]
    pub max_ticks: u64,
    /// Where the tick cap came from: `--max-ticks`, `[run] max_ticks` or the instance (the
    /// settle bound of its map and routes after the last fault).
    #[serde(default)]
    pub max_ticks_reason: String,
    /// How much lower than the runner's (its router's and recorder's) the fleet processes'
    /// CPU priority was, as `nice -n`.
    #[serde(default)]
    pub fleet_nice: i32,
    /// The same for the coordinator.
    #[serde(default)]
    pub coordinator_nice: i32,
    /// What the `forge` fault's stranger sent and read, when that fault was injected.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stranger: Option<crate::stranger::StrangerReport>,
    /// Where the executed trajectories come from, and the ticks robots have no record of.
    #[serde(default)]
    pub trajectories: TrajectoriesReport,
    /// What the agents received, per tick: what regions cut down.
    #[serde(default)]
    pub traffic: TrafficReport,
    /// A lifelong run (`--lifelong T`): its errands, checked against the trajectories, and
    /// their measures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lifelong: Option<crate::errands::LifelongReport>,
    /// How the robots were spread over agent processes (flat keys in the JSON).
    #[serde(flatten)]
    pub processes: ProcessesReport,
}

/// The agent processes of a run: `agent_processes`, `agents_per_process`, `process_faults`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProcessesReport {
    /// Agent processes the run started with (one per robot unless `agents_per_process` > 1).
    #[serde(default)]
    pub agent_processes: usize,
    /// Robots per agent process (the last process may have fewer).
    #[serde(default)]
    pub agents_per_process: usize,
    /// `kill-agent` / `restart-agent` faults that stopped a process running several robots,
    /// with every robot it stopped.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub process_faults: Vec<ProcessFault>,
}

/// An agent fault applied to a process hosting several robots: the whole process was killed
/// (and, for `restart-agent`, started again with all of them).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProcessFault {
    /// The fault as written, e.g. `kill-agent:5@10`.
    pub fault: String,
    /// The robot the fault named.
    pub robot: u32,
    /// Every robot of the process the fault stopped (`robot` included).
    pub stopped: Vec<u32>,
}

/// Messages the agents received (plans, heartbeats, peers' states and intents), summed over the
/// agents, in all and per tick of the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrafficReport {
    /// The fleet's region side in cells (0: regions off).
    pub region_size: u32,
    /// Ticks of the run (the longest any agent ran).
    pub ticks: u64,
    pub deliveries: u64,
    pub deliveries_per_tick: f64,
    /// Of the deliveries, peers' states and intents.
    pub peer_deliveries: u64,
    pub peer_deliveries_per_tick: f64,
    /// States the agents sent on the plain key (every agent hears those).
    pub plain_states_sent: u64,
}

impl TrafficReport {
    fn of(agents: &[crate::stats::AgentReadout]) -> Self {
        let ticks = agents.iter().map(|a| a.ticks).max().unwrap_or(0);
        let deliveries = agents.iter().map(|a| a.messages_received).sum::<u64>();
        let peer_deliveries = agents.iter().map(|a| a.peer_messages_received).sum::<u64>();
        let per_tick = |n: u64| if ticks == 0 { 0.0 } else { n as f64 / ticks as f64 };
        TrafficReport {
            region_size: 0,
            ticks,
            deliveries,
            deliveries_per_tick: per_tick(deliveries),
            peer_deliveries,
            peer_deliveries_per_tick: per_tick(peer_deliveries),
            plain_states_sent: agents.iter().map(|a| a.plain_states_sent).sum(),
        }
    }
}

/// The source of the executed run: `agents` when every robot's agent wrote its own trajectory
/// file (ground truth: what the robot did, whatever the network lost), `trace` when they come
/// from the states the runner received, `mixed` when some robots had no file.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrajectoriesReport {
    pub source: String,
    /// Robot-ticks with no recorded state (the robot's process did not run that tick, or its
    /// state was lost on the way for `trace`): its previous cell is assumed.
    pub missed_ticks: usize,
    /// Robots with missed ticks, and how many each.
    pub missed_ticks_by_robot: BTreeMap<u32, usize>,
}

/// The impairment injected into what every fleet process received (`--net-delay-ms`,
/// `--net-loss`), and the samples it delayed and dropped (from the processes' statistics).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NetworkReport {
    pub delay_ms: u64,
    pub jitter_ms: u64,
    pub loss: f64,
    pub samples_dropped: u64,
    pub samples_delayed: u64,
}

/// Stalls injected with `freeze-agent:ID` (SIGSTOP) and `resume-agent:ID` (SIGCONT).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FreezesReport {
    /// Freezes applied.
    pub count: usize,
    /// Ticks of the global clock between each freeze and its resume (to the run's last tick when
    /// never resumed), summed.
    pub ticks: u64,
    /// The same per robot.
    pub ticks_by_robot: BTreeMap<u32, u64>,
}

/// Vertex and swap conflicts in the executed run, split by the mode the robots were in.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Conflicts {
    pub vertex: usize,
    pub swap: usize,
    pub by_mode: ConflictsByMode,
}

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConflictsByMode {
    pub centralized: ConflictCount,
    pub fallback: ConflictCount,
}

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConflictCount {
    pub vertex: usize,
    pub swap: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FallbackReport {
    /// Robots that reported `fallback` at least once.
    pub agents_switched: usize,
    /// Longest time from a kill/freeze of the coordinator to an agent's first `fallback` state.
    pub detection_ms_max: Option<f64>,
    /// Longest time from a coordinator restart to the first state in which an agent that was in
    /// fallback follows it again (`centralized`, or `arrived` when it waits at its goal).
    pub rejoin_ms_max: Option<f64>,
    /// The same as `detection_ms_max` in ticks, from what the robots did (the agents' own
    /// records): from the fleet tick the fault was applied at to the first tick a robot executed
    /// in `fallback` (0: it executed that very tick in fallback). The `_ms` figure also holds
    /// the way to the runner's recorder, which on a loaded machine is the larger part.
    #[serde(default)]
    pub detection_ticks_max: Option<u64>,
    /// The same as `rejoin_ms_max` in ticks, from what the robots did.
    #[serde(default)]
    pub rejoin_ticks_max: Option<u64>,
    /// The same as `detection_ms_max` on the agents' own clocks: from the runner's wall-clock
    /// stamp of the fault to each robot's own switch to fallback (the first after the fault and
    /// before the next coordinator fault), from the agents' statistics. The runner and the
    /// agents share the machine's wall clock. Unlike `detection_ms_max`, it leaves out the way
    /// to the recorder, which a loaded machine makes the larger part.
    #[serde(default)]
    pub detection_ms_agents_max: Option<f64>,
    /// The same as `rejoin_ms_max` on the agents' own clocks: from the restart to the tick each
    /// robot first moved on the new coordinator's plan (or took itself back at its goal).
    #[serde(default)]
    pub rejoin_ms_agents_max: Option<f64>,
    /// Robot-ticks spent in `fallback` before arriving, summed over robots.
    pub ticks_in_fallback: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowsReport {
    pub planned: u64,
    pub missed_deadline: u64,
    pub repaired: u64,
    /// Windows whose robots were off the backbone's kept plan, so LaCAM searched again.
    #[serde(default)]
    pub lacam_searches: u64,
    /// Windows that committed the QUBO's window.
    #[serde(default)]
    pub qubo_won: u64,
    /// Robots left out of a window (two predicted on one cell), summed over windows.
    #[serde(default)]
    pub robots_left_out: u64,
    /// Windows planned after the time they had to be published by (0 in a calm run).
    #[serde(default)]
    pub late: u64,
    /// The living plan, when the coordinators kept one (`--window-planner living`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub living: Option<LivingReport>,
    pub plan_ms_p50: Option<f64>,
    pub plan_ms_p99: Option<f64>,
}

/// What the living plan did, over every coordinator of the run.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LivingReport {
    /// Sum of costs of the first coordinator's first plan, and of the last one's latest plan
    /// (each carried out in its order from where it began).
    pub soc_start: Option<u64>,
    pub soc_end: Option<u64>,
    /// Sum of costs the refinement removed, and the part accepted QUBO moves removed.
    pub improved_soc: u64,
    pub qubo_improved_soc: u64,
    /// Refined stretches spliced into the plan.
    pub refinements: u64,
    /// Searches for a new plan (LaCAM from the robots' states), by cause.
    pub replans: std::collections::BTreeMap<String, u64>,
    /// Repairs by cause (the robots whose slice no longer fit re-planned with the rest as
    /// obstacles in time), the robots re-planned, and the sum of costs the selection QUBO
    /// removed deciding them together.
    pub repairs: std::collections::BTreeMap<String, u64>,
    pub repaired_robots: u64,
    pub repair_qubo_soc: u64,
}

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MessagesReport {
    pub sent: u64,
    pub malformed_dropped: u64,
}

/// The checker's verdict on the executed trajectories.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Verdict {
    pub violations: Vec<Violation>,
    pub soc: usize,
    pub makespan: usize,
    pub soc_lb: usize,
}

/// Everything a report is computed from.
pub struct ReportInputs<'a> {
    pub trace: &'a [TraceLine],
    pub executed: &'a Executed,
    pub goals: &'a [Pos],
    pub verdict: &'a Verdict,
    pub coordinators: &'a [CoordinatorReadout],
    pub agents: &'a [AgentReadout],
}

/// Computes the report.
pub fn compute(inputs: &ReportInputs) -> Report {
    let executed = inputs.executed;
    let arrived =
        executed.paths.iter().zip(inputs.goals).filter(|(path, goal)| path.last() == Some(goal)).count();
    let agents = inputs.goals.len();
    Report {
        success: arrived == agents && inputs.verdict.violations.is_empty(),
        agents,
        arrived,
        makespan: inputs.verdict.makespan,
        soc: inputs.verdict.soc,
        soc_lb: inputs.verdict.soc_lb,
        conflicts: conflicts(&inputs.verdict.violations, executed),
        fallback: fallback(inputs.trace, executed, inputs.goals, inputs.agents),
        windows: windows(inputs.coordinators),
        messages: MessagesReport {
            sent: inputs.coordinators.iter().map(|c| c.messages_sent).sum::<u64>()
                + inputs.agents.iter().map(|a| a.messages_sent).sum::<u64>(),
            malformed_dropped: inputs.coordinators.iter().map(|c| c.malformed_dropped).sum::<u64>()
                + inputs.agents.iter().map(|a| a.malformed_dropped).sum::<u64>(),
        },
        stalls: inputs.agents.iter().map(|a| a.stalls).sum(),
        late_ticks: inputs.agents.iter().map(|a| a.late_ticks).sum(),
        news_waits: inputs.agents.iter().map(|a| a.news_waits).sum(),
        freezes: freezes(inputs.trace, executed),
        network: NetworkReport::default(),
        secure: false,
        topology: String::new(),
        topology_reason: String::new(),
        max_ticks: 0,
        max_ticks_reason: String::new(),
        fleet_nice: 0,
        coordinator_nice: 0,
        stranger: None,
        trajectories: TrajectoriesReport::default(),
        lifelong: None,
        processes: ProcessesReport::default(),
        traffic: TrafficReport::of(inputs.agents),
    }
}

/// The `freeze-agent` / `resume-agent` faults of the trace, paired per robot in tick order.
fn freezes(trace: &[TraceLine], executed: &Executed) -> FreezesReport {
    let last_tick = executed.paths.iter().map(|p| p.len() as u64).max().unwrap_or(0).saturating_sub(1);
    let mut frozen_since: BTreeMap<u32, u64> = BTreeMap::new();
    let mut out = FreezesReport::default();
    let add = |out: &mut FreezesReport, id: u32, ticks: u64| {
        out.ticks += ticks;
        *out.ticks_by_robot.entry(id).or_insert(0) += ticks;
    };
    let faults = trace.iter().filter_map(|line| match &line.event {
        TraceEvent::Fault { action, tick, .. } => action.parse::<FaultAction>().ok().map(|a| (a, *tick)),
        _ => None,
    });
    for (action, tick) in faults {
        match action {
            FaultAction::FreezeAgent(id) => {
                out.count += 1;
                frozen_since.entry(id).or_insert(tick);
            }
            FaultAction::ResumeAgent(id) => {
                if let Some(from) = frozen_since.remove(&id) {
                    add(&mut out, id, tick.saturating_sub(from));
                }
            }
            _ => {}
        }
    }
    for (id, from) in frozen_since {
        add(&mut out, id, last_tick.saturating_sub(from));
    }
    out
}

/// Counts vertex and swap conflicts; one is a fallback conflict when any robot involved was in
/// `fallback` at that tick (or, for a swap, the tick before).
fn conflicts(violations: &[Violation], executed: &Executed) -> Conflicts {
    let mode_at = |r: usize, t: usize| executed.modes.get(r).and_then(|m| m.get(t)).copied();
    let mut out = Conflicts::default();
    for v in violations {
        let time = v.time.unwrap_or(0);
        let in_fallback = v.robots.iter().any(|&r| {
            mode_at(r, time) == Some(Mode::Fallback)
                || (v.kind == ViolationKind::Swap && time > 0 && mode_at(r, time - 1) == Some(Mode::Fallback))
        });
        let bucket = if in_fallback { &mut out.by_mode.fallback } else { &mut out.by_mode.centralized };
        match v.kind {
            ViolationKind::Vertex => {
                out.vertex += 1;
                bucket.vertex += 1;
            }
            ViolationKind::Swap => {
                out.swap += 1;
                bucket.swap += 1;
            }
            _ => {}
        }
    }
    out
}

/// What a robot does after a fault: notice the coordinator is lost (kill, freeze), or follow
/// it again (restart, resume).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Reaction {
    Detection,
    Rejoin,
}

impl Reaction {
    /// The faults it reacts to.
    fn selects(self, action: &FaultAction) -> bool {
        match self {
            Reaction::Detection => {
                matches!(action, FaultAction::KillCoordinator | FaultAction::FreezeCoordinator)
            }
            Reaction::Rejoin => {
                matches!(action, FaultAction::RestartCoordinator | FaultAction::ResumeCoordinator)
            }
        }
    }

    /// The mode a robot must be in just before the fault to count: moving on the coordinator's
    /// plans (arrived robots keep reporting `arrived`), or in fallback.
    fn from(self) -> Mode {
        match self {
            Reaction::Detection => Mode::Centralized,
            Reaction::Rejoin => Mode::Fallback,
        }
    }

    /// The robot has reacted once it reports `mode`. A robot in fallback reports `fallback`
    /// even at its goal, so one that follows the coordinator again reports `centralized`, or
    /// `arrived` when it waits at its goal: counting `centralized` alone timed a robot that
    /// rejoined at its goal by the later plan that moved it off, seconds later.
    fn reached(self, mode: Mode) -> bool {
        match self {
            Reaction::Detection => mode == Mode::Fallback,
            Reaction::Rejoin => mode != Mode::Fallback,
        }
    }
}

/// For each fault `reaction` answers, and each robot in its `from` mode just before it, the
/// time from the fault to the robot's first state showing the reaction.
fn reactions<'a>(
    faults: &'a [AppliedFault],
    timeline: &'a BTreeMap<u32, Vec<(f64, Mode)>>,
    reaction: Reaction,
) -> impl Iterator<Item = f64> + 'a {
    faults.iter().filter(move |f| reaction.selects(&f.action)).flat_map(move |f| {
        let t_f = f.t_ms;
        timeline.values().filter_map(move |states| {
            (mode_before(states, t_f) == Some(reaction.from()))
                .then(|| first_after(states, t_f, reaction))
                .flatten()
        })
    })
}

/// The states of each robot in order of receipt: `(t_ms, mode)`.
fn state_timeline(trace: &[TraceLine]) -> BTreeMap<u32, Vec<(f64, Mode)>> {
    let mut timeline: BTreeMap<u32, Vec<(f64, Mode)>> = BTreeMap::new();
    for line in trace {
        if let TraceEvent::State(s) = &line.event {
            timeline.entry(s.robot).or_default().push((line.t_ms, s.mode));
        }
    }
    timeline
}

/// A fault the runner applied: when (on the runner's clock), at which fleet tick, and what.
struct AppliedFault {
    t_ms: f64,
    tick: u64,
    /// The runner's wall-clock stamp (absent in traces written before it was kept).
    unix_ms: Option<u64>,
    action: FaultAction,
}

/// The faults the runner applied, in order.
fn applied_faults(trace: &[TraceLine]) -> Vec<AppliedFault> {
    trace
        .iter()
        .filter_map(|line| match &line.event {
            TraceEvent::Fault { action, tick, unix_ms } => action.parse().ok().map(|action| AppliedFault {
                t_ms: line.t_ms,
                tick: *tick,
                unix_ms: *unix_ms,
                action,
            }),
            _ => None,
        })
        .collect()
}

/// For each fault `reaction` answers, at tick `k`, and each robot in its `from` mode at tick
/// `k - 1` of the executed run: the ticks from `k` to the robot's first tick showing it.
fn reaction_ticks<'a>(
    faults: &'a [AppliedFault],
    executed: &'a Executed,
    reaction: Reaction,
) -> impl Iterator<Item = u64> + 'a {
    faults.iter().filter(move |f| reaction.selects(&f.action)).flat_map(move |f| {
        let at = usize::try_from(f.tick).unwrap_or(usize::MAX);
        executed.modes.iter().filter_map(move |modes| {
            let before = modes.get(at.saturating_sub(1)).copied();
            let first = modes.iter().enumerate().skip(at).find(|(_, m)| reaction.reached(**m));
            (before == Some(reaction.from())).then_some(first).flatten().map(|(t, _)| (t - at) as u64)
        })
    })
}

/// For each fault `reaction` answers, and each robot that reacted to it by its own record
/// (before the next coordinator fault): the ms from the runner's stamp of the fault to the
/// robot's stamp of the reaction.
fn agent_reactions<'a>(
    faults: &'a [AppliedFault],
    agents: &'a [AgentReadout],
    reaction: Reaction,
) -> impl Iterator<Item = f64> + 'a {
    let coordinator_fault =
        |f: &AppliedFault| Reaction::Detection.selects(&f.action) || Reaction::Rejoin.selects(&f.action);
    faults.iter().enumerate().filter(move |(_, f)| reaction.selects(&f.action)).flat_map(move |(i, f)| {
        let from = f.unix_ms;
        let until = faults[i + 1..].iter().filter(|g| coordinator_fault(g)).find_map(|g| g.unix_ms);
        agents.iter().filter_map(move |a| {
            let from = from?;
            let stamps = match reaction {
                Reaction::Detection => &a.fallback_entered_unix_ms,
                Reaction::Rejoin => &a.rejoined_unix_ms,
            };
            let first = stamps.iter().find(|&&s| s >= from && until.is_none_or(|u| s < u))?;
            Some((first - from) as f64)
        })
    })
}

/// The mode of a robot's last state received before `t_ms`.
fn mode_before(states: &[(f64, Mode)], t_ms: f64) -> Option<Mode> {
    states.iter().take_while(|(t, _)| *t < t_ms).last().map(|s| s.1)
}

/// How long after `t_ms` the robot first reported a state showing `reaction`.
fn first_after(states: &[(f64, Mode)], t_ms: f64, reaction: Reaction) -> Option<f64> {
    states.iter().find(|(t, m)| *t >= t_ms && reaction.reached(*m)).map(|(t, _)| t - t_ms)
}

fn max_latency(values: impl Iterator<Item = f64>) -> Option<f64> {
    values.fold(None, |acc: Option<f64>, v| Some(acc.map_or(v, |a| a.max(v))))
}

/// Fallback metrics: detection after each kill/freeze for robots that were still moving
/// (arrived robots keep reporting `arrived`), rejoin after each restart for robots that were in
/// fallback at the restart.
fn fallback(
    trace: &[TraceLine],
    executed: &Executed,
    goals: &[Pos],
    agents: &[AgentReadout],
) -> FallbackReport {
    let timeline = state_timeline(trace);
    let faults = applied_faults(trace);
    let detections = reactions(&faults, &timeline, Reaction::Detection);
    let rejoins = reactions(&faults, &timeline, Reaction::Rejoin);
    let detection_ticks = reaction_ticks(&faults, executed, Reaction::Detection);
    let rejoin_ticks = reaction_ticks(&faults, executed, Reaction::Rejoin);
    FallbackReport {
        detection_ticks_max: detection_ticks.max(),
        rejoin_ticks_max: rejoin_ticks.max(),
        agents_switched: timeline
            .values()
            .filter(|states| states.iter().any(|s| s.1 == Mode::Fallback))
            .count(),
        detection_ms_max: max_latency(detections),
        rejoin_ms_max: max_latency(rejoins),
        detection_ms_agents_max: max_latency(agent_reactions(&faults, agents, Reaction::Detection)),
        rejoin_ms_agents_max: max_latency(agent_reactions(&faults, agents, Reaction::Rejoin)),
        ticks_in_fallback: ticks_in_fallback(executed, goals),
    }
}

/// Robot-ticks in `fallback` before each robot's final arrival (parked at its goal for good),
/// so a run that idles at the goals afterwards does not inflate it.
fn ticks_in_fallback(executed: &Executed, goals: &[Pos]) -> usize {
    executed
        .paths
        .iter()
        .zip(&executed.modes)
        .zip(goals)
        .map(|((path, modes), goal)| {
            let settled = path.iter().rposition(|p| p != goal).map_or(0, |t| t + 1);
            modes[..settled.min(modes.len())].iter().filter(|m| **m == Mode::Fallback).count()
        })
        .sum()
}

/// Window statistics summed over every coordinator of the run (restarts add one).
fn windows(coordinators: &[CoordinatorReadout]) -> WindowsReport {
    let plan_ms: Vec<f64> = coordinators.iter().flat_map(|c| c.plan_ms.iter().copied()).collect();
    WindowsReport {
        planned: coordinators.iter().map(|c| c.windows_planned).sum(),
        missed_deadline: coordinators.iter().map(|c| c.missed_deadline).sum(),
        repaired: coordinators.iter().map(|c| c.repaired).sum(),
        lacam_searches: coordinators.iter().map(|c| c.lacam_searches).sum(),
        qubo_won: coordinators.iter().map(|c| c.qubo_won).sum(),
        robots_left_out: coordinators.iter().map(|c| c.robots_left_out).sum(),
        late: coordinators.iter().map(|c| c.windows_late).sum(),
        living: living(coordinators),
        plan_ms_p50: percentile(&plan_ms, 50.0),
        plan_ms_p99: percentile(&plan_ms, 99.0),
    }
}

/// The living plan over the coordinators that kept one, in the order they ran.
fn living(coordinators: &[CoordinatorReadout]) -> Option<LivingReport> {
    let kept: Vec<&CoordinatorReadout> =
        coordinators.iter().filter(|c| c.living_soc_start.is_some()).collect();
    let first = kept.first()?;
    let by_cause = |counts: fn(&CoordinatorReadout) -> &std::collections::BTreeMap<String, u64>| {
        let mut sum = std::collections::BTreeMap::new();
        for c in &kept {
            for (cause, n) in counts(c) {
                *sum.entry(cause.clone()).or_insert(0) += n;
            }
        }
        sum
    };
    Some(LivingReport {
        soc_start: first.living_soc_start,
        soc_end: kept.last().and_then(|c| c.living_soc_end),
        improved_soc: kept.iter().map(|c| c.living_improved_soc).sum(),
        qubo_improved_soc: kept.iter().map(|c| c.qubo_improved_soc).sum(),
        refinements: kept.iter().map(|c| c.living_adopted).sum(),
        replans: by_cause(|c| &c.replans),
        repairs: by_cause(|c| &c.living_repairs),
        repaired_robots: kept.iter().map(|c| c.living_repaired_robots).sum(),
        repair_qubo_soc: kept.iter().map(|c| c.living_repair_qubo_soc).sum(),
    })
}

fn ticks(value: Option<u64>) -> String {
    value.map_or_else(|| "-".to_string(), |v| v.to_string())
}

fn ms(value: Option<f64>) -> String {
    value.map_or_else(|| "-".to_string(), |v| format!("{v:.1} ms"))
}

impl Report {
    /// The short human-readable table printed at the end of a run.
    pub fn table(&self) -> String {
        let c = &self.conflicts;
        let rows = [
            ("success", self.success.to_string()),
            ("arrived", format!("{}/{}", self.arrived, self.agents)),
            ("makespan", self.makespan.to_string()),
            ("soc (lower bound)", format!("{} ({})", self.soc, self.soc_lb)),
            (
                "conflicts v/s",
                format!(
                    "{}/{} (centralized {}/{}, fallback {}/{})",
                    c.vertex,
                    c.swap,
                    c.by_mode.centralized.vertex,
                    c.by_mode.centralized.swap,
                    c.by_mode.fallback.vertex,
                    c.by_mode.fallback.swap
                ),
            ),
            (
                "fallback",
                format!(
                    "{} agents, {} robot-ticks",
                    self.fallback.agents_switched, self.fallback.ticks_in_fallback
                ),
            ),
            ("detection max", ms(self.fallback.detection_ms_max)),
            ("rejoin max", ms(self.fallback.rejoin_ms_max)),
            (
                "at the agents",
                format!(
                    "detection {}, rejoin {}",
                    ms(self.fallback.detection_ms_agents_max),
                    ms(self.fallback.rejoin_ms_agents_max)
                ),
            ),
            (
                "in ticks (robots)",
                format!(
                    "detection {}, rejoin {}",
                    ticks(self.fallback.detection_ticks_max),
                    ticks(self.fallback.rejoin_ticks_max)
                ),
            ),
            (
                "windows",
                format!(
                    "{} planned, {} missed deadline, {} repaired, {} QUBO won, {} LaCAM searches, {} robots left out",
                    self.windows.planned,
                    self.windows.missed_deadline,
                    self.windows.repaired,
                    self.windows.qubo_won,
                    self.windows.lacam_searches,
                    self.windows.robots_left_out
                ),
            ),
            ("windows late", self.windows.late.to_string()),
            ("plan p50/p99", format!("{} / {}", ms(self.windows.plan_ms_p50), ms(self.windows.plan_ms_p99))),
            (
                "messages",
                format!("{} sent, {} malformed dropped", self.messages.sent, self.messages.malformed_dropped),
            ),
            ("stalls", self.stalls.to_string()),
            ("late ticks", self.late_ticks.to_string()),
            ("news waits", self.news_waits.to_string()),
        ];
        let mut rows = rows.to_vec();
        if let Some(l) = &self.lifelong {
            let m = &l.measures;
            rows.push((
                "errands",
                format!(
                    "{} done of {} handed out in {} ticks, {} skipped",
                    m.errands_done, m.errands_handed, l.ticks, l.errands_skipped
                ),
            ));
            rows.push((
                "throughput",
                format!(
                    "{} per tick, free-flow bound {} ({:.3} of it)",
                    m.throughput, m.free_flow_bound, m.throughput_over_bound
                ),
            ));
            rows.push(("idle ticks", format!("{} in all, {} at most", m.idle_ticks_total, m.idle_ticks_max)));
            if let Some(v) = &l.errand_violation {
                rows.push(("errand check", v.clone()));
            }
        }
        let p = &self.processes;
        if p.agents_per_process > 1 {
            rows.push((
                "agent processes",
                format!("{} ({} robots each)", p.agent_processes, p.agents_per_process),
            ));
        }
        for f in &p.process_faults {
            rows.push(("process fault", format!("{} stopped robots {:?}", f.fault, f.stopped)));
        }
        if let Some(l) = &self.windows.living {
            let soc = |v: Option<u64>| v.map_or_else(|| "-".to_string(), |v| v.to_string());
            let by_cause = |counts: &std::collections::BTreeMap<String, u64>| -> String {
                let parts: Vec<String> =
                    counts.iter().filter(|(_, n)| **n > 0).map(|(c, n)| format!("{c} {n}")).collect();
                if parts.is_empty() { "none".to_string() } else { parts.join(", ") }
            };
            rows.push((
                "living plan",
                format!(
                    "SoC {} at start, {} at end; {} refinements removed {} (QUBO {}); re-plans: {}; repairs: {} ({} robots, joint QUBO removed {})",
                    soc(l.soc_start),
                    soc(l.soc_end),
                    l.refinements,
                    l.improved_soc,
                    l.qubo_improved_soc,
                    by_cause(&l.replans),
                    by_cause(&l.repairs),
                    l.repaired_robots,
                    l.repair_qubo_soc
                ),
            ));
        }
        if self.freezes.count > 0 {
            rows.push(("agent freezes", format!("{} ({} ticks)", self.freezes.count, self.freezes.ticks)));
        }
        let n = &self.network;
        if n.delay_ms > 0 || n.jitter_ms > 0 || n.loss > 0.0 {
            rows.push((
                "network",
                format!(
                    "delay {} ± {} ms, loss {}%: {} samples delayed, {} dropped",
                    n.delay_ms,
                    n.jitter_ms,
                    n.loss * 100.0,
                    n.samples_delayed,
                    n.samples_dropped
                ),
            ));
        }
        if !self.topology.is_empty() {
            let why = if self.topology_reason.is_empty() {
                String::new()
            } else {
                format!(" ({})", self.topology_reason)
            };
            rows.push(("topology", format!("{}{why}", self.topology)));
        }
        if self.max_ticks > 0 {
            rows.push(("tick cap", format!("{} ({})", self.max_ticks, self.max_ticks_reason)));
        }
        if self.fleet_nice != 0 || self.coordinator_nice != 0 {
            rows.push((
                "fleet priority",
                format!(
                    "agents nice {}, coordinator nice {} below the runner's",
                    self.fleet_nice, self.coordinator_nice
                ),
            ));
        }
        if self.secure {
            rows.push(("secured", "mutual TLS + access control".to_string()));
        }
        if let Some(s) = &self.stranger {
            rows.push((
                "stranger",
                format!("{} forged sent, {} read, {} links", s.forged_sent, s.messages_read, s.peers_linked),
            ));
        }
        let width = rows.iter().map(|r| r.0.len()).max().unwrap_or(0);
        rows.iter().map(|(k, v)| format!("{k:<width$}  {v}\n")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::tests::state;
    use crate::trace::{TrackedRobot, rebuild};

    fn fault(t_ms: f64, action: &str, tick: u64) -> TraceLine {
        let unix_ms = Some(WALL + t_ms as u64);
        TraceLine { t_ms, event: TraceEvent::Fault { action: action.into(), tick, unix_ms } }
    }

    /// The wall clock at the runner's start in the traces of these tests.
    const WALL: u64 = 1_700_000_000_000;

    /// Two robots; the coordinator is killed at 100 ms and restarted at 400 ms.
    fn kill_and_restart_trace() -> Vec<TraceLine> {
        use Mode::*;
        vec![
            state(0.0, 0, 0, [0, 0], Centralized),
            state(0.0, 1, 0, [2, 0], Centralized),
            state(50.0, 0, 1, [1, 0], Centralized),
            state(50.0, 1, 1, [2, 1], Centralized),
            fault(100.0, "kill-coordinator", 1),
            state(103.0, 0, 1, [1, 0], Fallback),
            state(130.0, 1, 1, [2, 1], Fallback),
            state(150.0, 0, 2, [1, 1], Fallback),
            state(150.0, 1, 2, [2, 2], Fallback),
            fault(400.0, "restart-coordinator", 3),
            state(450.0, 0, 3, [1, 1], Fallback),
            state(450.0, 1, 3, [2, 2], Arrived),
            state(700.0, 0, 4, [1, 1], Centralized),
            state(750.0, 0, 5, [1, 2], Arrived),
            state(750.0, 1, 5, [2, 2], Arrived),
        ]
    }

    /// The report of `trace` for robots starting at `starts` (ids in order) with `goals`.
    fn report_of(trace: &[TraceLine], starts: &[[u32; 2]], goals: &[Pos], verdict: Verdict) -> Report {
        let robots: Vec<TrackedRobot> =
            (0u32..).zip(starts).map(|(id, &[x, y])| TrackedRobot { id, start: Pos::new(x, y) }).collect();
        let executed = rebuild(trace, &robots);
        compute(&ReportInputs {
            trace,
            executed: &executed,
            goals,
            verdict: &verdict,
            coordinators: &[],
            agents: &[],
        })
    }

    #[test]
    fn detection_rejoin_and_fallback_ticks_come_from_the_trace() {
        let goals = [Pos::new(1, 2), Pos::new(2, 2)];
        let verdict = Verdict { violations: vec![], soc: 7, makespan: 5, soc_lb: 5 };
        let report = report_of(&kill_and_restart_trace(), &[[0, 0], [2, 0]], &goals, verdict);
        assert!(report.success);
        assert_eq!(report.arrived, 2);
        assert_eq!(report.fallback.agents_switched, 2);
        assert_eq!(report.fallback.detection_ms_max, Some(30.0));
        assert_eq!(report.fallback.rejoin_ms_max, Some(300.0));
        // Both robots executed the kill's tick 1 in fallback; robot 0 was back at tick 4, a tick
        // after the restart's tick 3, robot 1 (at its goal) at tick 3.
        assert_eq!(report.fallback.detection_ticks_max, Some(0));
        assert_eq!(report.fallback.rejoin_ticks_max, Some(1));
        // robot 0 is in fallback at ticks 1..=3, robot 1 at tick 1
        assert_eq!(report.fallback.ticks_in_fallback, 4);
    }

    /// The agents' own stamps give detection and rejoin without the way to the recorder: each
    /// robot's first switch after the fault and before the next coordinator fault counts.
    #[test]
    fn detection_and_rejoin_on_the_agents_clocks_come_from_their_stamps() {
        let robots: Vec<TrackedRobot> = [[0, 0], [2, 0]]
            .iter()
            .zip(0u32..)
            .map(|(&[x, y], id)| TrackedRobot { id, start: Pos::new(x, y) })
            .collect();
        let trace = kill_and_restart_trace();
        let executed = rebuild(&trace, &robots);
        let agents = [
            // An earlier false alarm (before the kill) is not the kill's detection; the
            // fallback after the restart is not either.
            AgentReadout {
                fallback_entered_unix_ms: vec![WALL + 20, WALL + 104, WALL + 420],
                rejoined_unix_ms: vec![WALL + 40, WALL + 690],
                ..Default::default()
            },
            AgentReadout {
                fallback_entered_unix_ms: vec![WALL + 111],
                rejoined_unix_ms: vec![WALL + 445],
                ..Default::default()
            },
        ];
        let verdict = Verdict { violations: vec![], soc: 7, makespan: 5, soc_lb: 5 };
        let goals = [Pos::new(1, 2), Pos::new(2, 2)];
        let report = compute(&ReportInputs {
            trace: &trace,
            executed: &executed,
            goals: &goals,
            verdict: &verdict,
            coordinators: &[],
            agents: &agents,
        });
        assert_eq!(report.fallback.detection_ms_agents_max, Some(11.0));
        assert_eq!(report.fallback.rejoin_ms_agents_max, Some(290.0));
        // without stamps (an older agent, or a run with no fault) there is no figure
        let json = serde_json::to_value(report_of(&trace, &[[0, 0], [2, 0]], &goals, verdict)).unwrap();
        assert!(json["fallback"]["detection_ms_agents_max"].is_null());
    }

    /// A robot in fallback at its goal follows the restarted coordinator by waiting there: its
    /// rejoin is its first `arrived` state, not the later plan that moves it off its goal.
    #[test]
    fn a_robot_that_rejoins_at_its_goal_rejoins_when_it_reports_arrived() {
        use Mode::*;
        let trace = vec![
            state(0.0, 0, 0, [0, 0], Centralized),
            state(50.0, 0, 1, [1, 0], Centralized),
            fault(100.0, "kill-coordinator", 1),
            state(130.0, 0, 1, [1, 0], Fallback),
            fault(400.0, "restart-coordinator", 3),
            state(450.0, 0, 3, [1, 0], Fallback),
            state(480.0, 0, 4, [1, 0], Arrived),
            state(900.0, 0, 8, [1, 1], Centralized),
            state(1000.0, 0, 9, [1, 0], Arrived),
        ];
        let verdict = Verdict { violations: vec![], soc: 9, makespan: 9, soc_lb: 1 };
        let report = report_of(&trace, &[[0, 0]], &[Pos::new(1, 0)], verdict);
        assert_eq!(report.fallback.detection_ms_max, Some(30.0));
        assert_eq!(report.fallback.rejoin_ms_max, Some(80.0));
        assert_eq!(report.fallback.rejoin_ticks_max, Some(1));
    }

    fn violation(kind: ViolationKind, robots: Vec<usize>, time: usize) -> Violation {
        Violation { kind, robots, time: Some(time), cells: Vec::new(), message: String::new() }
    }

    #[test]
    fn conflicts_are_split_by_mode_and_fail_the_run() {
        let violations = vec![
            violation(ViolationKind::Vertex, vec![0, 1], 0),
            violation(ViolationKind::Swap, vec![0, 1], 2),
            violation(ViolationKind::Vertex, vec![0, 1], 2),
            violation(ViolationKind::Jump, vec![1], 2),
        ];
        let goals = [Pos::new(1, 2), Pos::new(2, 2)];
        let verdict = Verdict { violations, soc: 7, makespan: 5, soc_lb: 5 };
        let report = report_of(&kill_and_restart_trace(), &[[0, 0], [2, 0]], &goals, verdict);
        assert!(!report.success);
        assert_eq!((report.conflicts.vertex, report.conflicts.swap), (2, 1));
        assert_eq!(report.conflicts.by_mode.centralized, ConflictCount { vertex: 1, swap: 0 });
        assert_eq!(report.conflicts.by_mode.fallback, ConflictCount { vertex: 1, swap: 1 });
    }

    #[test]
    fn stats_are_summed_and_percentiles_taken() {
        let coordinators = [
            CoordinatorReadout {
                windows_planned: 3,
                missed_deadline: 1,
                repaired: 0,
                plan_ms: vec![1.0, 2.0, 3.0],
                messages_sent: 10,
                malformed_dropped: 2,
                ..Default::default()
            },
            CoordinatorReadout { windows_planned: 1, plan_ms: vec![10.0], ..Default::default() },
        ];
        let agents = [
            AgentReadout { stalls: 2, messages_sent: 5, malformed_dropped: 1, ..Default::default() },
            AgentReadout { stalls: 1, messages_sent: 5, ..Default::default() },
        ];
        let executed = rebuild(&[], &[]);
        let report = compute(&ReportInputs {
            trace: &[],
            executed: &executed,
            goals: &[],
            verdict: &Verdict::default(),
            coordinators: &coordinators,
            agents: &agents,
        });
        assert_eq!(report.windows.planned, 4);
        assert_eq!(report.windows.missed_deadline, 1);
        assert_eq!(report.windows.plan_ms_p50, Some(2.0));
        assert_eq!(report.windows.plan_ms_p99, Some(10.0));
        assert_eq!(report.messages, MessagesReport { sent: 20, malformed_dropped: 3 });
        assert_eq!(report.stalls, 3);
        assert_eq!(report.fallback.detection_ms_max, None);
    }

    #[test]
    fn report_json_has_exactly_the_documented_keys() {
        let executed = rebuild(&[], &[]);
        let report = compute(&ReportInputs {
            trace: &[],
            executed: &executed,
            goals: &[],
            verdict: &Verdict::default(),
            coordinators: &[],
            agents: &[],
        });
        let json = serde_json::to_value(&report).unwrap();
        let keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
        let mut expected = vec![
            "success",
            "agents",
            "arrived",
            "makespan",
            "soc",
            "soc_lb",
            "conflicts",
            "fallback",
            "windows",
            "messages",
            "stalls",
            "late_ticks",
            "news_waits",
            "freezes",
            "network",
            "secure",
            "topology",
            "topology_reason",
            "max_ticks",
            "max_ticks_reason",
            "fleet_nice",
            "coordinator_nice",
            "trajectories",
            "agent_processes",
            "agents_per_process",
            "traffic",
        ];
        expected.sort();
        let mut keys = keys;
        keys.sort();
        assert_eq!(keys, expected);
        assert!(json["conflicts"]["by_mode"]["fallback"]["swap"].is_number());
        assert!(json["fallback"]["detection_ms_max"].is_null());
        assert!(json["windows"]["plan_ms_p99"].is_null());
        assert!(json["messages"]["malformed_dropped"].is_number());
        assert_eq!(json["traffic"]["deliveries_per_tick"], 0.0);
    }

    #[test]
    fn traffic_is_summed_over_agents_per_tick() {
        let a = |ticks, received, peers| AgentReadout {
            ticks,
            messages_received: received,
            peer_messages_received: peers,
            plain_states_sent: 1,
            ..Default::default()
        };
        let t = TrafficReport::of(&[a(10, 30, 20), a(8, 10, 5)]);
        assert_eq!((t.ticks, t.deliveries, t.peer_deliveries, t.plain_states_sent), (10, 40, 25, 2));
        assert_eq!((t.deliveries_per_tick, t.peer_deliveries_per_tick), (4.0, 2.5));
    }

    #[test]
    fn percentile_uses_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 50.0), Some(50.0));
        assert_eq!(percentile(&v, 99.0), Some(99.0));
        assert_eq!(percentile(&[5.0], 99.0), Some(5.0));
        assert_eq!(percentile(&[], 50.0), None);
    }
}
