//! Deterministic simulation of a whole fleet (the method of FoundationDB's simulator and
//! TigerBeetle's VOPR): the coordinator machine and N agent machines on a simulated clock and
//! network, all randomness drawn from one seed.
//!
//! The [`World`] is the nodes' lifecycle (starting, killing, freezing, stalling, cutting off
//! and restarting processes, and the liveliness tokens that go with it) and the event queue;
//! around it, a module each: [`network`] (latency, jitter, loss, duplication, reordering),
//! [`faults`] (the fault injector's schedules), [`clock`] (each node's skewed, drifting clock),
//! [`codec`] (every message through the fleet's wire codec), [`stranger`] (forged messages
//! that must be dropped and counted), [`lost_tokens`] (liveliness puts lost when a link comes
//! back), [`maps`] (small random maps, and MovingAI maps with tens
//! to hundreds of robots), [`scripted`] (a scenario file's faults instead of random ones) and
//! [`check`] (the invariants, on what the robots did). After the run every tick is checked;
//! once the faults are over every robot must reach its goal (on a [`lifelong`] seed, every
//! errand handed out before the last fault must be done). The same seed replays the same
//! trajectories exactly; what a seed draws beyond its classic run ([`Coverage`]) comes from
//! generators of its own, so a seed pinned before those came in still means what it did.
//!
//! Each seed also draws the fleet's region grid (regions off, or small regions with a random
//! listening radius and beacon period, to stress them on these small maps): a peer's state
//! on a region key reaches an agent only if the network had learnt, when it was sent, that the
//! agent listens to that region (subscriptions take a token's delay to spread), and the agent
//! still listens when it arrives; plain-key states, intents, heartbeats and plans reach their
//! subscribers as before. Those deliveries are counted ([`SimOutcome::peer_deliveries`]).

pub mod check;
pub mod clock;
pub mod codec;
pub mod faults;
pub mod lifelong;
pub mod lost_tokens;
pub mod maps;
pub mod network;
pub mod scripted;
pub mod stranger;

use check::{ErrandCounts, ErrandLog, History, Violation};
use clock::Clocks;
use faults::{FaultAction, FaultSchedule};
use lifelong::Lifelong;
use lost_tokens::LostTokens;
use network::{NetModel, Network};
use qfleet_agent::machine::{self as agent, Agent};
use qfleet_common::distance::{DistanceCache, DistanceTable};
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::PlannerConfig;
use qfleet_common::protocol::{FleetTiming, TokenOwner};
use qfleet_common::scenario::{FleetPlanner, RobotSpec};
use qfleet_common::wire::{Encoding, WireMessage};
use qfleet_coordinator::machine::{self as coord, Coordinator};
use qfleet_coordinator::serve::fleet::RobotBook;
use qfleet_coordinator::serve::pipeline::WindowPlanner;
use qfleet_net::regions::{Region, RegionGrid};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap, VecDeque};
use std::sync::Arc;
use std::time::Duration;
use stranger::{Stranger, Target};

/// Simulated time starts here (a plausible unix time, so epochs look like the real ones).
const T0: Duration = Duration::from_millis(1_700_000_000_000);
const TICK: Duration = Duration::from_millis(100);
/// Ticks after the last fault within which every robot must have arrived (the least bound; a
/// map's own is [`settle_ticks_for`]).
pub const SETTLE_TICKS: u64 = 400;

/// How far from a robot whose agent is down for good another robot's goal may be out of reach
/// for good: the cells that robot may have moved into after its last state.
const DEAD_REACH: u32 = 1;

/// Ticks after the last scheduled fault (or the start) the stranger keeps forging.
const STRANGER_TICKS_AFTER_FAULTS: u64 = 20;

/// A window planned slower than this is counted as a "slow-planner" fault.
pub const SLOW_PLAN_MS: u64 = 100;

/// How many times its longest route a fleet may take to come home after its last fault.
const SETTLE_ROUTE_FACTOR: u64 = 4;

/// The settle bound of a fleet on a map: [`SETTLE_TICKS`], or four times the longest of its
/// robots' shortest routes when that is longer. A fixed bound judged big maps by small ones: the
/// warehouse's 450 robots need over 500 ticks after a restart, and a fleet that took four times
/// its longest route would be stuck, not slow.
pub fn settle_ticks_for(grid: &Grid, robots: &[RobotSpec]) -> u64 {
    let longest = robots
        .iter()
        .filter_map(|r| DistanceTable::from_target(grid, grid.index(r.goal)).distance(grid.index(r.start)))
        .max()
        .unwrap_or(0);
    SETTLE_TICKS.max(u64::from(longest) * SETTLE_ROUTE_FACTOR)
}

/// The kinds of fault the simulator injects, as counted in [`SimOutcome::faults`] when they
/// happen (a message lost, duplicated, delayed past the base latency or overtaking an earlier
/// one on its link; a window planned slower than [`SLOW_PLAN_MS`]; a fault action carried out,
/// a second coordinator started among them;
/// a forged message dropped by the machine it reached), and four conditions beside them:
/// "clock-skew", the nodes whose clocks are off the true time ([`clock`]), "json-codec", the
/// seeds whose messages go as JSON ([`codec`]), "large-map", the seeds on a MovingAI map
/// ([`maps`]), "qubo-windows", the seeds whose coordinator plans QUBO windows, and "lifelong",
/// the seeds run as a lifelong fleet ([`lifelong`]).
pub const FAULT_KINDS: [&str; 19] = [
    "delay",
    "loss",
    "duplicate",
    "reorder",
    "partition",
    "kill-coordinator",
    "freeze-coordinator",
    "restart-coordinator",
    "crash-agent",
    "stall-agent",
    "slow-planner",
    "forged",
    "second-coordinator",
    "clock-skew",
    "json-codec",
    "large-map",
    "qubo-windows",
    "lifelong",
    "token-put-lost",
];

/// How the coordinator's windows were planned.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct WindowCounts {
    pub planned: u64,
    /// The QUBO's window beat the backbone's steps.
    pub qubo_won: u64,
    /// The livelock detector gave the window to the backbone.
    pub forced_backbone: u64,
    /// The robots had left the backbone's plan: LaCAM searched again.
    pub lacam_runs: u64,
    /// LaCAM found no plan: PIBT steps.
    pub pibt: u64,
    /// The planner found nothing valid.
    pub failed: u64,
}

impl WindowCounts {
    fn add(&mut self, o: &qfleet_coordinator::serve::pipeline::Outcome) {
        self.planned += 1;
        self.qubo_won += u64::from(o.qubo_won);
        self.forced_backbone += u64::from(o.forced_backbone);
        self.lacam_runs += u64::from(o.lacam_run);
        self.pibt += u64::from(o.pibt_backbone);
        self.failed += u64::from(o.paths.is_none());
    }
}

/// What one seed did.
#[derive(Clone, Debug, Default)]
pub struct SimOutcome {
    pub seed: u64,
    pub robots: usize,
    /// Ticks simulated (the last tick any robot executed).
    pub ticks: u64,
    pub violations: Vec<Violation>,
    /// Faults injected, by kind.
    pub faults: BTreeMap<&'static str, u64>,
    pub arrived: bool,
    /// Robots at their goals at the end.
    pub at_goal: usize,
    /// Per robot: the tick after which it stayed on its goal (see [`History::cost`]); the
    /// sum of costs and the makespan when every robot arrived.
    pub costs: Vec<u64>,
    /// The seed's region grid.
    pub regions: RegionGrid,
    /// What the coordinator's planner did with its windows.
    pub windows: WindowCounts,
    /// After the latest coordinator restart, if there was one.
    pub rejoins: Option<RejoinCounts>,
    /// Peers' states and intents that reached an agent.
    pub peer_deliveries: u64,
    /// Of those, the ones on region keys.
    pub region_deliveries: u64,
    /// Per robot: its cell after each tick it executed (see [`History::trajectory`]): a seed
    /// replays exactly when these are equal.
    pub trajectories: Vec<Vec<(u64, Pos)>>,
    /// Coordinator epochs the robots moved by.
    pub epochs_followed: usize,
    /// A lifelong seed's errands.
    pub errands: Option<ErrandCounts>,
}

impl SimOutcome {
    pub fn ok(&self) -> bool {
        self.violations.is_empty()
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Node {
    /// Coordinator [`MAIN`], or the [`RIVAL`] started beside it.
    Coordinator(usize),
    Agent(usize),
}

/// The coordinator the faults are scheduled for.
const MAIN: usize = 0;
/// A second coordinator, started while the first still runs ([`rival`]).
const RIVAL: usize = 1;

/// What reaches a node: an input of its machine.
#[derive(Clone, Debug)]
pub(crate) enum Payload {
    Agent(agent::Input),
    Coordinator(coord::Input),
}

#[derive(Clone, Debug)]
enum Event {
    Deliver {
        to: Node,
        payload: Payload,
        /// For a liveliness change: the incarnation of `to` it was meant for. A process started
        /// since learns the live tokens from the liveliness history instead, so a change meant
        /// for its predecessor (a token lost by a link that has since been replaced) is dropped.
        incarnation: Option<u32>,
        /// The region key a state went on (`None`: any other key).
        region: Option<Region>,
    },
    /// The network learns agent `agent`'s subscriptions `area` (version `version` of its
    /// incarnation `incarnation`).
    AreaKnown {
        agent: usize,
        incarnation: u32,
        version: u64,
        area: Vec<Region>,
    },
    Wake(Node),
    /// A planned window comes back to coordinator incarnation `incarnation`.
    Planned {
        coordinator: usize,
        incarnation: u32,
        outcome: Box<qfleet_coordinator::serve::pipeline::Outcome>,
    },
    Fault(FaultAction),
    /// The stranger forges its next message.
    Stranger,
    /// A forged message reaches `to`.
    Forged {
        to: Target,
        payload: Payload,
    },
}

struct Scheduled {
    at: Duration,
    seq: u64,
    event: Event,
}

impl PartialEq for Scheduled {
    fn eq(&self, other: &Self) -> bool {
        (self.at, self.seq) == (other.at, other.seq)
    }
}
impl Eq for Scheduled {}
impl PartialOrd for Scheduled {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Scheduled {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.at, self.seq).cmp(&(other.at, other.seq))
    }
}

struct CoordinatorSlot {
    machine: Option<Coordinator>,
    zid: String,
    incarnation: u32,
    frozen: bool,
    backlog: VecDeque<Payload>,
    wake_at: Option<Duration>,
}

impl CoordinatorSlot {
    fn new() -> Self {
        CoordinatorSlot {
            machine: None,
            zid: String::new(),
            incarnation: 0,
            frozen: false,
            backlog: VecDeque::new(),
            wake_at: None,
        }
    }
}

struct AgentSlot {
    machine: Option<Agent>,
    zid: String,
    incarnation: u32,
    wake_at: Option<Duration>,
    /// The regions the agent listens to (its subscribers, at once).
    area: Vec<Region>,
    /// The regions the network routes to it (its subscriptions as they have spread) and the
    /// version of that area.
    routed: (u64, Vec<Region>),
    /// Versions of the areas the agent declared.
    area_versions: u64,
    /// Stalled ([`FaultAction::StallAgent`]): what reached it since.
    stalled: Option<Vec<agent::Input>>,
    /// The newest epoch its machines took ([`agent::Output::EpochTaken`]), as its epoch file
    /// keeps it: a restarted machine starts with it as its floor.
    epoch_floor: Option<u64>,
}

impl AgentSlot {
    fn new() -> Self {
        AgentSlot {
            machine: None,
            zid: String::new(),
            incarnation: 0,
            wake_at: None,
            area: Vec::new(),
            routed: (0, Vec::new()),
            area_versions: 0,
            stalled: None,
            epoch_floor: None,
        }
    }
}

/// Where a world's faults come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Schedule {
    /// Drawn from the seed, on a network drawn from it too.
    Random,
    /// None, on a clean network.
    Clean,
    /// A scenario file's, on a network drawn from the seed ([`scripted`]).
    Scripted,
}

/// One simulated fleet.
pub struct World {
    rng: Xoshiro256PlusPlus,
    now: Duration,
    seq: u64,
    queue: BinaryHeap<Reverse<Scheduled>>,
    net: Network<(Node, Node)>,
    grid: Arc<Grid>,
    distances: Arc<DistanceCache>,
    robots: Vec<RobotSpec>,
    planner: WindowPlanner,
    agent_cfg: PlannerConfig,
    /// The [`MAIN`] coordinator and the [`RIVAL`].
    coordinators: [CoordinatorSlot; 2],
    agents: Vec<AgentSlot>,
    partitioned: Vec<bool>,
    /// When the token losses of a robot's latest partition arrive (its heal is announced later).
    token_loss_at: Vec<Duration>,
    history: History,
    faults: BTreeMap<&'static str, u64>,
    /// The fleet clock's origin, as the first heartbeat told it (for restarted agents).
    fleet_origin: Option<Duration>,
    last_fault_tick: u64,
    planner_delay_max_ms: u64,
    regions: RegionGrid,
    peer_deliveries: u64,
    region_deliveries: u64,
    /// Print every input and output (`QFLEET_SIM_TRACE=1`), to study a failing seed.
    trace: bool,
    /// Print the coordinator's log lines, with their simulated time.
    log_coordinator: bool,
    /// Ticks after the last fault within which every robot must have arrived.
    settle_ticks: u64,
    windows: WindowCounts,
    /// Since the latest coordinator restart: how its robots in fallback came back.
    rejoins: Option<Rejoins>,
    /// What each node's clock reads (its machine's `now`).
    clocks: Clocks,
    /// No coordinator is ever started: the agents plan among themselves from a shared clock
    /// origin (a scripted `no-coordinator`).
    no_coordinator: bool,
    /// The encoding every message goes through ([`codec`]).
    encoding: Encoding,
    /// The seed's stranger, forging messages until `stranger_until`.
    stranger: Option<Stranger>,
    /// Token puts lost on a partition's heal ([`lost_tokens`]).
    lost_tokens: LostTokens,
    stranger_until: Duration,
    /// A lifelong seed's errands, and what its robots did with them.
    lifelong: Option<Lifelong>,
    errand_log: ErrandLog,
}

/// The robots in fallback when a coordinator restarted, and how long they took to follow its
/// plans again (what the runner's `rejoin_ms_max` measures on real processes).
#[derive(Clone, Debug)]
struct Rejoins {
    at: Duration,
    /// Robots in fallback at the restart.
    in_fallback: usize,
    /// Of those, the ones that have not taken a plan of it yet.
    pending: BTreeSet<usize>,
    /// The latest rejoin so far, after the restart.
    latest: Duration,
}

/// Rejoins after a coordinator restart, in simulated time.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct RejoinCounts {
    /// Robots in fallback at the restart.
    pub in_fallback: usize,
    /// Of those, the ones still in fallback at the end.
    pub not_rejoined: usize,
    /// The latest rejoin, in ms after the restart.
    pub max_ms: u64,
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// The true time tick `tick` starts, as planned (the fleet starts about half a second in).
fn tick_start(tick: u64) -> Duration {
    T0 + ms(500) + TICK * tick as u32
}

/// The region grid of a seed, drawn from its own generator so the rest of the seed's draws are
/// those of a run without regions: off for a quarter of the seeds, else regions of 1 to 4 cells
/// (or 8: one region for the whole map), a radius of 2 to 6 and a beacon period below it.
/// `QFLEET_SIM_REGIONS=off` turns them off for every seed (the same runs as before regions, to
/// tell a region finding from an older one).
fn random_regions(seed: u64) -> RegionGrid {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7265_6769_6f6e_7321);
    if rng.random_bool(0.25) || std::env::var_os("QFLEET_SIM_REGIONS").is_some_and(|v| v == "off") {
        return RegionGrid::off();
    }
    let size = if rng.random_bool(0.1) { 8 } else { rng.random_range(1..=4) };
    let radius = rng.random_range(2..=6u32);
    let beacon = rng.random_range(1..=u64::from(radius.saturating_sub(2).max(1)));
    RegionGrid { size, radius, beacon }
}

/// The coordinator's window planner of a seed, drawn from its own generator (so the seed's
/// other draws are those of a run with the classical windows): the fleet's default, QUBO
/// windows against the cautious backbone, for half of the seeds (`QFLEET_SIM_PLANNER=classical`
/// or `qubo` sets it for all).
fn random_planner(seed: u64) -> FleetPlanner {
    match std::env::var("QFLEET_SIM_PLANNER").as_deref() {
        Ok("classical") => return FleetPlanner::Classical,
        Ok("qubo") => return FleetPlanner::Qubo,
        _ => {}
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x706c_616e_6e65_7221);
    if rng.random_bool(0.5) { FleetPlanner::Qubo } else { FleetPlanner::Classical }
}

/// A random map with `n` robots whose goals are reachable.
fn random_fleet(rng: &mut Xoshiro256PlusPlus) -> (Grid, Vec<RobotSpec>) {
    loop {
        let (w, h) = (rng.random_range(5..=8u32), rng.random_range(5..=8u32));
        let mut grid = Grid::open(w, h);
        let walls = rng.random_range(0..=(w * h / 8));
        for _ in 0..walls {
            let p = Pos::new(rng.random_range(0..w), rng.random_range(0..h));
            grid.set_free(p, false);
        }
        let free: Vec<Pos> =
            (0..h).flat_map(|y| (0..w).map(move |x| Pos::new(x, y))).filter(|p| grid.is_free(*p)).collect();
        let n = rng.random_range(2..=5usize);
        if free.len() < 2 * n + 4 {
            continue;
        }
        let mut cells = free.clone();
        for i in (1..cells.len()).rev() {
            cells.swap(i, rng.random_range(0..=i));
        }
        let d = DistanceCache::new();
        let robots: Vec<RobotSpec> = (0..n)
            .map(|i| RobotSpec { id: i as u32, start: cells[i], goal: cells[n + i], start_time: 0 })
            .collect();
        let connected =
            robots.iter().all(|r| d.to_goal(&grid, r.goal).distance(grid.index(r.start)).is_some());
        if connected {
            return (grid, robots);
        }
    }
}

impl World {
    /// The fleet, network and fault schedule of `seed`.
    pub fn new(seed: u64) -> Self {
        Self::with(seed, Coverage::ALL)
    }

    /// The fleet, network and fault schedule of `seed`, with what `coverage` adds.
    pub fn with(seed: u64, coverage: Coverage) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        // A large seed draws its small fleet all the same, so its network and faults are drawn
        // as they would be on the small map.
        let (mut grid, mut robots) = random_fleet(&mut rng);
        let mut map_error = None;
        if coverage.large_maps && maps::is_large(seed) {
            match maps::large_fleet(seed) {
                Ok((_, g, r)) => (grid, robots) = (g, r),
                Err(e) => map_error = Some(e),
            }
        }
        let large = robots.len() > 5;
        let mut world = Self::build(rng, grid, robots, random_regions(seed), Schedule::Random);
        if large {
            world.count("large-map");
            world.settle_ticks = settle_ticks_for(&world.grid, &world.robots);
        }
        if let Some(message) = map_error {
            world.history.violations.push(Violation { tick: 0, kind: "map", message });
        }
        if coverage.clocks {
            world.clocks = Clocks::random(seed, world.robots.len());
        }
        for _ in 0..world.clocks.skewed() {
            world.count("clock-skew");
        }
        if coverage.json {
            world.encoding = codec::random_encoding(seed);
        }
        if world.encoding == Encoding::Json {
            world.count("json-codec");
        }
        if coverage.rival {
            world.schedule(faults::rival(seed));
        }
        world.stranger = Stranger::random(seed).filter(|_| coverage.stranger);
        if coverage.lost_tokens {
            world.lost_tokens = LostTokens::random(seed);
        }
        let start = world.tick_time(0);
        if let Some(s) = world.stranger.as_mut() {
            let first = start + ms(s.pause_ms());
            world.stranger_until = world.tick_time(world.last_fault_tick + STRANGER_TICKS_AFTER_FAULTS);
            world.push(first, Event::Stranger);
        }
        if random_planner(seed) == FleetPlanner::Qubo {
            world.planner.kind = FleetPlanner::Qubo;
            world.count("qubo-windows");
        }
        if coverage.lifelong && !large {
            let starts: Vec<Pos> = world.robots.iter().map(|r| r.start).collect();
            world.lifelong = Lifelong::random(seed, &world.grid, &starts);
            if world.lifelong.is_some() {
                world.count("lifelong");
                world.settle_ticks = lifelong::LIFELONG_SETTLE_TICKS;
            }
        }
        world
    }

    /// `robots` on `grid` with region grid `regions`, the network and planner of `seed`, and
    /// no fault (a traffic measurement).
    pub fn fleet(seed: u64, grid: Grid, robots: Vec<RobotSpec>, regions: RegionGrid) -> Self {
        let rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        Self::build(rng, grid, robots, regions, Schedule::Clean)
    }

    fn build(
        mut rng: Xoshiro256PlusPlus,
        grid: Grid,
        robots: Vec<RobotSpec>,
        regions: RegionGrid,
        schedule: Schedule,
    ) -> Self {
        let grid = Arc::new(grid);
        let distances = Arc::new(DistanceCache::new());
        let net = Network::new(NetModel::random(&mut rng));
        let cfg = PlannerConfig { window: 6, commit: 2, reads: 1, sweeps: 20, ..PlannerConfig::default() };
        let planner = WindowPlanner {
            grid: grid.clone(),
            distances: distances.clone(),
            cfg: cfg.clone(),
            kind: FleetPlanner::Classical,
            walled: Arc::default(),
            time: qfleet_net::clock::Timebase::new(),
        };
        let n = robots.len();
        let starts: Vec<Pos> = robots.iter().map(|r| r.start).collect();
        let history = History::new(grid.clone(), &starts);
        let mut world = World {
            planner_delay_max_ms: if rng.random_bool(0.2) { 150 } else { 30 },
            rng,
            now: T0,
            seq: 0,
            queue: BinaryHeap::new(),
            net,
            grid,
            distances,
            robots,
            planner,
            agent_cfg: PlannerConfig { window: 6, reads: 1, sweeps: 20, ..PlannerConfig::default() },
            coordinators: [CoordinatorSlot::new(), CoordinatorSlot::new()],
            agents: (0..n).map(|_| AgentSlot::new()).collect(),
            partitioned: vec![false; n],
            token_loss_at: vec![T0; n],
            history,
            faults: BTreeMap::new(),
            fleet_origin: None,
            last_fault_tick: 0,
            regions,
            peer_deliveries: 0,
            region_deliveries: 0,
            trace: std::env::var_os("QFLEET_SIM_TRACE").is_some(),
            log_coordinator: false,
            settle_ticks: SETTLE_TICKS,
            windows: WindowCounts::default(),
            rejoins: None,
            clocks: Clocks::exact(n),
            no_coordinator: false,
            encoding: Encoding::Bincode,
            stranger: None,
            lost_tokens: LostTokens::off(),
            stranger_until: T0,
            lifelong: None,
            errand_log: ErrandLog::new(n),
        };
        if schedule == Schedule::Scripted {
            return world;
        }
        if schedule == Schedule::Clean {
            world.net = Network::new(NetModel::CLEAN);
            world.planner_delay_max_ms = 30;
            return world;
        }
        let faults = faults::random(&mut world.rng, world.robots.len());
        world.schedule(faults);
        world
    }

    /// Coordinator `k`'s clock now.
    fn coordinator_now(&self, k: usize) -> Duration {
        self.clocks.coordinator(k).local(T0, self.now)
    }

    fn count(&mut self, kind: &'static str) {
        *self.faults.entry(kind).or_default() += 1;
    }

    fn push(&mut self, at: Duration, event: Event) {
        self.seq += 1;
        self.queue.push(Reverse(Scheduled { at, seq: self.seq, event }));
    }

    /// The time tick `tick` starts, as planned (the fleet starts about half a second in).
    fn tick_time(&self, tick: u64) -> Duration {
        tick_start(tick)
    }

    /// Put `schedule`'s faults on the queue.
    fn schedule(&mut self, schedule: FaultSchedule) {
        for (at, action) in schedule.events {
            self.push(at, Event::Fault(action));
        }
        self.last_fault_tick = self.last_fault_tick.max(schedule.last_tick);
    }

    /// Send `payload` from `from` to `to` over the simulated network.
    fn send(&mut self, from: Node, to: Node, payload: Payload) {
        self.send_on(from, to, payload, None);
    }

    /// Send `payload`, a state on the key of `region` (`None`: another key): it goes to an
    /// agent only if the network routes that region to it.
    fn send_on(&mut self, from: Node, to: Node, payload: Payload, region: Option<Region>) {
        let cut = |n: Node, p: &[bool]| matches!(n, Node::Agent(i) if p[i]);
        if cut(from, &self.partitioned) || cut(to, &self.partitioned) {
            return;
        }
        if let (Some(r), Node::Agent(j)) = (region, to)
            && self.agents[j].routed.1.binary_search(&r).is_err()
        {
            return;
        }
        let faults = &mut self.faults;
        let due = self
            .net
            .send(&mut self.rng, self.now, (from, to), &mut |kind| *faults.entry(kind).or_default() += 1);
        for at in due {
            self.push(at, Event::Deliver { to, payload: payload.clone(), incarnation: None, region });
        }
    }

    /// A liveliness change, delivered reliably (Zenoh's liveliness is not lossy) after a delay.
    fn token(&mut self, to: Node, payload: Payload) {
        let delay = self.net.model.base_ms + self.rng.random_range(0..=40);
        let at = self.now + ms(delay);
        let incarnation = Some(self.incarnation(to));
        self.push(at, Event::Deliver { to, payload, incarnation, region: None });
    }

    fn incarnation(&self, node: Node) -> u32 {
        match node {
            Node::Coordinator(k) => self.coordinators[k].incarnation,
            Node::Agent(i) => self.agents[i].incarnation,
        }
    }

    /// Agent `i`'s token (session `zid`) appears (`alive`) or vanishes for every running
    /// coordinator, and theirs for it too when `both_ways`.
    fn link_coordinators(&mut self, i: usize, zid: &str, alive: bool, both_ways: bool) {
        for k in [MAIN, RIVAL] {
            if self.coordinators[k].machine.is_none() {
                continue;
            }
            let token = coord::Input::Token { robot: i as u32, zid: zid.to_string(), alive };
            self.token(Node::Coordinator(k), Payload::Coordinator(token));
            if both_ways {
                let zid = self.coordinators[k].zid.clone();
                self.token(Node::Agent(i), Payload::Agent(agent::Input::CoordinatorToken { zid, alive }));
            }
        }
    }

    /// Agent `i`'s partition healed: the running coordinators' tokens reach it again, and its
    /// token reaches each of them but where the heal loses the put ([`lost_tokens`]).
    fn heal_coordinator_links(&mut self, i: usize, zid: &str) {
        for k in [MAIN, RIVAL] {
            if self.coordinators[k].machine.is_none() {
                continue;
            }
            if self.lost_tokens.heal_loses(k, i) {
                self.count("token-put-lost");
            } else {
                let token = coord::Input::Token { robot: i as u32, zid: zid.to_string(), alive: true };
                self.token(Node::Coordinator(k), Payload::Coordinator(token));
            }
            let zid = self.coordinators[k].zid.clone();
            self.token(Node::Agent(i), Payload::Agent(agent::Input::CoordinatorToken { zid, alive: true }));
        }
    }

    /// Coordinator `k`'s process ends: its token vanishes for every agent.
    fn stop_coordinator(&mut self, k: usize) {
        let slot = &mut self.coordinators[k];
        if slot.machine.take().is_none() {
            return;
        }
        slot.wake_at = None;
        let zid = slot.zid.clone();
        for i in 0..self.agents.len() {
            if self.agents[i].machine.is_some() {
                let zid = zid.clone();
                self.token(
                    Node::Agent(i),
                    Payload::Agent(agent::Input::CoordinatorToken { zid, alive: false }),
                );
            }
        }
    }

    fn start_coordinator(&mut self, k: usize) {
        self.lost_tokens.restarted(k);
        let slot = &mut self.coordinators[k];
        slot.incarnation += 1;
        slot.zid =
            if k == MAIN { format!("c{}", slot.incarnation) } else { format!("r{}", slot.incarnation) };
        let timing = FleetTiming::with_tick(TICK);
        let settings = coord::CoordinatorSettings {
            timing,
            expect: self.robots.len(),
            epoch: self.coordinator_now(k).as_millis() as u64,
            commit: self.planner.cfg.commit,
            window: self.planner.cfg.window,
            scenario_robots: self.robots.clone(),
            zid: self.coordinators[k].zid.clone(),
        };
        let fleet = RobotBook::new(self.robots.iter().map(|r| r.id), timing.staleness());
        let mut machine = Coordinator::new(
            self.coordinator_now(k),
            self.grid.clone(),
            self.distances.clone(),
            fleet,
            settings,
        );
        if let Some(l) = &self.lifelong {
            machine.set_errands(l.errands(&self.grid));
        }
        self.coordinators[k].machine = Some(machine);
        self.coordinators[k].frozen = false;
        self.coordinators[k].backlog.clear();
        // Its token reaches the agents; the agents' tokens reach it (liveliness history).
        let zid = self.coordinators[k].zid.clone();
        for i in 0..self.agents.len() {
            if self.agents[i].machine.is_some() && !self.partitioned[i] {
                self.token(
                    Node::Agent(i),
                    Payload::Agent(agent::Input::CoordinatorToken { zid: zid.clone(), alive: true }),
                );
                let azid = self.agents[i].zid.clone();
                self.token(
                    Node::Coordinator(k),
                    Payload::Coordinator(coord::Input::Token { robot: i as u32, zid: azid, alive: true }),
                );
            }
        }
        self.step_node(Node::Coordinator(k), None);
    }

    fn start_agent(&mut self, i: usize, at: Pos) {
        self.lost_tokens.new_session(i);
        let slot = &mut self.agents[i];
        slot.incarnation += 1;
        slot.area.clear();
        slot.routed = (0, Vec::new());
        slot.area_versions = 0;
        slot.zid = format!("a{i}.{}", slot.incarnation);
        let spec = &self.robots[i];
        let settings = agent::AgentSettings {
            id: spec.id,
            start: at,
            goal: spec.goal,
            start_time: 0,
            timing: FleetTiming::with_tick(TICK),
            clock_origin_ms: if self.no_coordinator {
                // As the runner tells every agent of a fleet without a coordinator.
                Some(tick_start(0).as_millis() as u64)
            } else if slot.incarnation > 1 {
                self.fleet_origin.map(|o| o.as_millis() as u64)
            } else {
                None
            },
            zid: slot.zid.clone(),
            regions: self.regions,
            fleet: self
                .robots
                .iter()
                .map(|r| agent::Sighting { robot: r.id, cell: r.start, tick: 0 })
                .collect(),
            epoch_floor: slot.epoch_floor,
        };
        slot.machine = Some(Agent::new(settings, self.grid.clone(), self.agent_cfg.clone()));
        let zid = slot.zid.clone();
        // Announce its token; learn the live ones.
        for j in 0..self.agents.len() {
            if j != i && self.agents[j].machine.is_some() && !self.partitioned[j] {
                self.token(
                    Node::Agent(j),
                    Payload::Agent(agent::Input::PeerToken {
                        robot: i as u32,
                        zid: zid.clone(),
                        alive: true,
                    }),
                );
                let pz = self.agents[j].zid.clone();
                self.token(
                    Node::Agent(i),
                    Payload::Agent(agent::Input::PeerToken { robot: j as u32, zid: pz, alive: true }),
                );
            }
        }
        self.link_coordinators(i, &zid, true, true);
        self.step_node(Node::Agent(i), None);
    }

    /// Tokens of agent `i` vanish for everyone (crash: at once) or everyone's for it too
    /// (partition: when the link's lease runs out, 3 to 10 ticks later).
    fn tokens_lost(&mut self, i: usize, both_ways: bool) {
        let saved = self.now;
        if both_ways {
            self.now += ms(self.rng.random_range(300..=1000));
            self.token_loss_at[i] = self.now + ms(self.net.model.base_ms + 41);
        }
        let zid = self.agents[i].zid.clone();
        for j in 0..self.agents.len() {
            if j != i && self.agents[j].machine.is_some() {
                self.token(
                    Node::Agent(j),
                    Payload::Agent(agent::Input::PeerToken {
                        robot: i as u32,
                        zid: zid.clone(),
                        alive: false,
                    }),
                );
                if both_ways {
                    let pz = self.agents[j].zid.clone();
                    self.token(
                        Node::Agent(i),
                        Payload::Agent(agent::Input::PeerToken { robot: j as u32, zid: pz, alive: false }),
                    );
                }
            }
        }
        self.link_coordinators(i, &zid, false, both_ways);
        self.now = saved;
    }

    fn apply_fault(&mut self, action: FaultAction) {
        match action {
            FaultAction::KillCoordinator => {
                self.count("kill-coordinator");
                self.stop_coordinator(MAIN);
            }
            FaultAction::StartRival => {
                if self.coordinators[RIVAL].machine.is_none() {
                    self.count("second-coordinator");
                    self.start_coordinator(RIVAL);
                }
            }
            FaultAction::StopRival => self.stop_coordinator(RIVAL),
            FaultAction::RestartCoordinator => {
                self.count("restart-coordinator");
                let pending: BTreeSet<usize> = (0..self.agents.len())
                    .filter(|&i| self.agents[i].machine.as_ref().is_some_and(|m| m.in_fallback()))
                    .collect();
                let in_fallback = pending.len();
                self.rejoins = Some(Rejoins { at: self.now, in_fallback, pending, latest: Duration::ZERO });
                self.start_coordinator(MAIN);
            }
            FaultAction::FreezeCoordinator => {
                self.count("freeze-coordinator");
                self.coordinators[MAIN].frozen = true;
            }
            FaultAction::ResumeCoordinator => {
                self.coordinators[MAIN].frozen = false;
                while let Some(p) = self.coordinators[MAIN].backlog.pop_front() {
                    if self.coordinators[MAIN].machine.is_none() {
                        break;
                    }
                    self.step_node(Node::Coordinator(MAIN), Some(p));
                }
                self.step_node(Node::Coordinator(MAIN), None);
            }
            FaultAction::StallAgent(i) => {
                if self.agents[i].machine.is_some() && self.agents[i].stalled.is_none() {
                    self.count("stall-agent");
                    self.agents[i].stalled = Some(Vec::new());
                }
            }
            FaultAction::ResumeAgent(i) => {
                if let Some(backlog) = self.agents[i].stalled.take() {
                    self.step_agent(i, backlog);
                }
            }
            FaultAction::CrashAgent(i) => {
                if self.agents[i].machine.is_some() {
                    self.count("crash-agent");
                    self.agents[i].stalled = None;
                    self.agents[i].machine = None;
                    self.agents[i].wake_at = None;
                    self.errand_log.forgot(i);
                    self.tokens_lost(i, false);
                }
            }
            FaultAction::RestartAgent(i) => {
                if self.agents[i].machine.is_none() {
                    let at = self.history.cell(i);
                    self.start_agent(i, at);
                }
            }
            FaultAction::Partition(i) => {
                if !self.partitioned[i] && self.agents[i].machine.is_some() {
                    self.count("partition");
                    for k in [MAIN, RIVAL] {
                        if self.coordinators[k].machine.is_some() {
                            self.lost_tokens.cut_off(k, i);
                        }
                    }
                    self.tokens_lost(i, true);
                    self.partitioned[i] = true;
                }
            }
            FaultAction::Heal(i) => {
                if self.partitioned[i] {
                    self.partitioned[i] = false;
                    let saved = self.now;
                    self.now = self.now.max(self.token_loss_at[i]);
                    if self.agents[i].machine.is_some() {
                        let zid = self.agents[i].zid.clone();
                        for j in 0..self.agents.len() {
                            if j != i && self.agents[j].machine.is_some() && !self.partitioned[j] {
                                self.token(
                                    Node::Agent(j),
                                    Payload::Agent(agent::Input::PeerToken {
                                        robot: i as u32,
                                        zid: zid.clone(),
                                        alive: true,
                                    }),
                                );
                                let pz = self.agents[j].zid.clone();
                                self.token(
                                    Node::Agent(i),
                                    Payload::Agent(agent::Input::PeerToken {
                                        robot: j as u32,
                                        zid: pz,
                                        alive: true,
                                    }),
                                );
                            }
                        }
                        self.heal_coordinator_links(i, &zid);
                    }
                    self.now = saved;
                }
            }
        }
    }

    /// Step one node with `payload` (or a wake-up) and carry out its outputs.
    fn step_node(&mut self, node: Node, payload: Option<Payload>) {
        match node {
            Node::Coordinator(k) => {
                if self.coordinators[k].frozen {
                    if let Some(p) = payload {
                        self.coordinators[k].backlog.push_back(p);
                    }
                    return;
                }
                let input = match payload {
                    Some(Payload::Coordinator(i)) => i,
                    Some(Payload::Agent(_)) => return,
                    None => coord::Input::Wake,
                };
                let now = self.now;
                let local = self.coordinator_now(k);
                if self.trace && !matches!(input, coord::Input::Wake | coord::Input::Planned(_)) {
                    eprintln!("{:>6} c{k} <- {input:?}", (now - T0).as_millis());
                }
                let Some(m) = self.coordinators[k].machine.as_mut() else { return };
                let outputs = m.step(local, input);
                let wake = self.clocks.coordinator(k).true_time(T0, m.next_wake(local));
                if self.trace {
                    for o in &outputs {
                        if !matches!(o, coord::Output::Plan(_)) {
                            eprintln!("{:>6} c{k} -> {o:?}", (now - T0).as_millis());
                        }
                    }
                }
                self.schedule_wake(Node::Coordinator(k), wake);
                for o in outputs {
                    self.coordinator_output(k, o);
                }
            }
            Node::Agent(i) => {
                let input = match payload {
                    Some(Payload::Agent(a)) => a,
                    Some(Payload::Coordinator(_)) => return,
                    None => agent::Input::Wake,
                };
                if let Some(backlog) = self.agents[i].stalled.as_mut() {
                    if !matches!(input, agent::Input::Wake) {
                        backlog.push(input);
                    }
                    return;
                }
                self.step_agent(i, vec![input]);
            }
        }
    }

    /// Step agent `i` over `inputs` (all in by now), then carry out what it says.
    fn step_agent(&mut self, i: usize, inputs: Vec<agent::Input>) {
        let now = self.now;
        let Some(m) = self.agents[i].machine.as_mut() else { return };
        if self.trace {
            for input in &inputs {
                eprintln!("{:>6} a{i} <- {input:?}", (now - T0).as_millis());
            }
        }
        let clock = self.clocks.agents[i];
        let local = clock.local(T0, now);
        let outputs = m.step_all(local, inputs);
        let wake = clock.true_time(T0, m.next_wake(local));
        let epoch = m.epoch();
        if !m.in_fallback()
            && let Some(r) = self.rejoins.as_mut()
            && r.pending.remove(&i)
        {
            r.latest = r.latest.max(now.saturating_sub(r.at));
        }
        if self.trace {
            for o in &outputs {
                eprintln!("{:>6} a{i} -> {o:?}", (now - T0).as_millis());
            }
        }
        self.schedule_wake(Node::Agent(i), wake);
        for o in outputs {
            self.agent_output(i, o);
        }
        self.history.accepted(i, epoch);
    }

    fn schedule_wake(&mut self, node: Node, at: Duration) {
        let at = at.max(self.now + Duration::from_micros(100));
        let slot = match node {
            Node::Coordinator(k) => &mut self.coordinators[k].wake_at,
            Node::Agent(i) => &mut self.agents[i].wake_at,
        };
        if slot.is_none_or(|w| at < w || w <= self.now) {
            *slot = Some(at);
            self.push(at, Event::Wake(node));
        }
    }

    /// Send what `input` makes to every agent, from the coordinator (one message each).
    fn send_to_every_agent(&mut self, k: usize, input: impl Fn() -> agent::Input) {
        for i in 0..self.agents.len() {
            self.send(Node::Coordinator(k), Node::Agent(i), Payload::Agent(input()));
        }
    }

    /// `msg` through the codec, as its publisher encodes it and its subscribers decode it; a
    /// codec fault is a violation, and the message is lost.
    fn wire<T: WireMessage + PartialEq + std::fmt::Debug>(&mut self, msg: T) -> Option<T> {
        match codec::round_trip(&msg, self.encoding) {
            Ok(back) => Some(back),
            Err(message) => {
                let tick = self.history.last_tick();
                self.history.violations.push(Violation { tick, kind: "codec", message });
                None
            }
        }
    }

    fn coordinator_output(&mut self, k: usize, output: coord::Output) {
        match output {
            coord::Output::Heartbeat { msg, .. } => {
                let Some(msg) = self.wire(msg) else { return };
                if k == MAIN && self.fleet_origin.is_none() {
                    self.fleet_origin = Some(self.now.saturating_sub(TICK * msg.tick as u32));
                }
                self.send_to_every_agent(k, || agent::Input::Heartbeat { msg: msg.clone(), source: None });
            }
            coord::Output::Relay { msg, .. } => {
                let Some(msg) = self.wire(msg) else { return };
                let msg = Arc::new(msg);
                self.send_to_every_agent(k, || agent::Input::RelayedStates {
                    msg: msg.clone(),
                    source: None,
                });
            }
            coord::Output::Send { msg, .. } => {
                let Some(msg) = self.wire(msg) else { return };
                let to = Node::Agent(msg.robot as usize);
                self.send(Node::Coordinator(k), to, Payload::Agent(agent::Input::Plan { msg, source: None }));
            }
            coord::Output::Errand { msg, .. } => {
                let Some(msg) = self.wire(msg) else { return };
                let tick = self.fleet_tick();
                self.errand_log.sent(msg.errand, tick, (k, self.coordinators[k].incarnation));
                let to = Node::Agent(msg.robot as usize);
                self.send(
                    Node::Coordinator(k),
                    to,
                    Payload::Agent(agent::Input::Errand { msg, source: None }),
                );
            }
            coord::Output::Plan(job) => {
                let outcome = self.planner.plan_blocking(job);
                self.windows.add(&outcome);
                let delay = self.rng.random_range(1..=self.planner_delay_max_ms);
                if delay > SLOW_PLAN_MS {
                    self.count("slow-planner");
                }
                let incarnation = self.coordinators[k].incarnation;
                let outcome = Box::new(outcome);
                self.push(self.now + ms(delay), Event::Planned { coordinator: k, incarnation, outcome });
            }
            coord::Output::Log { level, message } => {
                if self.log_coordinator {
                    eprintln!("{:>8} ms c{k} {level:?}: {message}", (self.now - T0).as_millis());
                }
            }
            coord::Output::CancelPlanning => {}
            // A liveliness query: answered with the robot's token if its agent runs and is linked.
            coord::Output::AskTokens { robot } => {
                let i = robot as usize;
                if self.linked(i) && !self.lost_tokens.is_lost(k, i) {
                    let zid = self.agents[i].zid.clone();
                    let token = coord::Input::Token { robot, zid, alive: true };
                    self.token(Node::Coordinator(k), Payload::Coordinator(token));
                }
            }
            // The simulated planner needs no warming: the fleet's start goes on at once.
            coord::Output::WarmUp { .. } => {
                let payload = Payload::Coordinator(coord::Input::WarmedUp);
                self.push(
                    self.now,
                    Event::Deliver { to: Node::Coordinator(k), payload, incarnation: None, region: None },
                );
            }
        }
    }

    /// Send what agent `i` publishes for the coordinator to each one running.
    fn send_to_coordinators(&mut self, i: usize, input: coord::Input) {
        if self.coordinators[RIVAL].machine.is_some() {
            self.send(Node::Agent(i), Node::Coordinator(RIVAL), Payload::Coordinator(input.clone()));
        }
        self.send(Node::Agent(i), Node::Coordinator(MAIN), Payload::Coordinator(input));
    }

    fn agent_output(&mut self, i: usize, output: agent::Output) {
        match output {
            agent::Output::State(msg, region) => {
                if self.lifelong.is_some() {
                    self.errand_log.state(i, self.fleet_tick(), msg.errand, msg.errand_done);
                }
                let Some(msg) = self.wire(msg) else { return };
                let to_coord =
                    coord::Input::State { msg: msg.clone(), encoding: self.encoding, source: None };
                self.send_to_coordinators(i, to_coord);
                for j in 0..self.agents.len() {
                    if j != i {
                        let input = agent::Input::PeerState { msg: msg.clone(), source: None };
                        self.send_on(Node::Agent(i), Node::Agent(j), Payload::Agent(input), region);
                    }
                }
            }
            agent::Output::Area(area) => {
                // Its subscribers change at once; the network learns of them after a delay.
                let slot = &mut self.agents[i];
                slot.area = area.clone();
                slot.area_versions += 1;
                let (version, incarnation) = (slot.area_versions, slot.incarnation);
                let at = self.now + ms(self.net.model.base_ms + self.rng.random_range(0..=40));
                self.push(at, Event::AreaKnown { agent: i, incarnation, version, area });
            }
            agent::Output::Intent(msg, region) => {
                let Some(msg) = self.wire(msg) else { return };
                let to_coord = coord::Input::Intent { msg: msg.clone(), source: None };
                self.send_to_coordinators(i, to_coord);
                for j in 0..self.agents.len() {
                    if j != i {
                        let input = agent::Input::PeerIntent { msg: msg.clone(), source: None };
                        self.send_on(Node::Agent(i), Node::Agent(j), Payload::Agent(input), region);
                    }
                }
            }
            agent::Output::Moved { tick, from, to, epoch } => self.history.moved(i, tick, from, to, epoch),
            agent::Output::AskTokens(owner) => self.answer_token_query(i, owner),
            // The agent's disk, which a crash keeps.
            agent::Output::EpochTaken(epoch) => {
                let floor = &mut self.agents[i].epoch_floor;
                *floor = (*floor).max(Some(epoch));
            }
            agent::Output::Log { .. } => {}
        }
    }

    /// Whether agent `i` runs and is linked to the rest of the fleet.
    fn linked(&self, i: usize) -> bool {
        self.agents.get(i).is_some_and(|a| a.machine.is_some()) && !self.partitioned[i]
    }

    /// Agent `i`'s liveliness query, answered with the live tokens it asks for that it can reach.
    fn answer_token_query(&mut self, i: usize, owner: TokenOwner) {
        if !self.linked(i) {
            return;
        }
        match owner {
            TokenOwner::Coordinator => {
                for k in [MAIN, RIVAL] {
                    if self.coordinators[k].machine.is_some() {
                        let zid = self.coordinators[k].zid.clone();
                        let input = agent::Input::CoordinatorToken { zid, alive: true };
                        self.token(Node::Agent(i), Payload::Agent(input));
                    }
                }
            }
            TokenOwner::Robot(robot) => {
                let j = robot as usize;
                if j != i && self.linked(j) {
                    let zid = self.agents[j].zid.clone();
                    let input = agent::Input::PeerToken { robot, zid, alive: true };
                    self.token(Node::Agent(i), Payload::Agent(input));
                }
            }
        }
    }

    /// The fleet's tick now, by the true clock.
    fn fleet_tick(&self) -> u64 {
        (self.now.saturating_sub(self.tick_time(0)).as_millis() / TICK.as_millis()) as u64
    }

    fn all_arrived(&self) -> bool {
        self.missing().is_empty()
    }

    /// The robots not on their goals, but for those whose agent is down for good (a script
    /// that kills an agent and never restarts it), and those whose goal is within
    /// [`DEAD_REACH`] of such a robot: nobody can tell whether it stopped there or one step on
    /// after its last state, so no robot may ever take those cells.
    fn missing(&self) -> Vec<usize> {
        let dead: Vec<Pos> = (0..self.robots.len())
            .filter(|&i| self.agents[i].machine.is_none())
            .map(|i| self.history.cell(i))
            .collect();
        (0..self.robots.len())
            .filter(|&i| self.agents[i].machine.is_some() && self.history.cell(i) != self.robots[i].goal)
            .filter(|&i| dead.iter().all(|d| d.manhattan(self.robots[i].goal) > DEAD_REACH))
            .collect()
    }

    /// Run to the end: all robots home after the faults, or the tick limit.
    pub fn run(mut self, seed: u64) -> SimOutcome {
        if self.trace {
            self.print_map();
        }
        if !self.no_coordinator {
            self.start_coordinator(MAIN);
        }
        for i in 0..self.robots.len() {
            let start = self.robots[i].start;
            self.start_agent(i, start);
        }
        let limit = self.tick_time(self.last_fault_tick + self.settle_ticks);
        let faults_over = self.tick_time(self.last_fault_tick + 1);
        while let Some(Reverse(next)) = self.queue.pop() {
            if next.at > limit {
                break;
            }
            self.now = next.at;
            match next.event {
                Event::Deliver { to, payload, incarnation, region } => {
                    if incarnation.is_some_and(|i| i != self.incarnation(to)) {
                        continue;
                    }
                    let alive = match to {
                        Node::Coordinator(k) => self.coordinators[k].machine.is_some(),
                        Node::Agent(i) => {
                            self.agents[i].machine.is_some() && !self.partitioned[i]
                                || self.is_token(&payload)
                        }
                    };
                    // A region state reaches only a subscriber still listening to that region.
                    let listening = match (to, region) {
                        (Node::Agent(i), Some(r)) => self.agents[i].area.binary_search(&r).is_ok(),
                        _ => true,
                    };
                    if alive && listening {
                        if let (Node::Agent(_), Payload::Agent(p)) = (to, &payload)
                            && matches!(
                                p,
                                agent::Input::PeerState { .. }
                                    | agent::Input::PeerIntent { .. }
                                    | agent::Input::RelayedStates { .. }
                            )
                        {
                            self.peer_deliveries += 1;
                            self.region_deliveries += u64::from(region.is_some());
                        }
                        self.step_node(to, Some(payload));
                    }
                }
                Event::AreaKnown { agent, incarnation, version, area } => {
                    let slot = &mut self.agents[agent];
                    if slot.incarnation == incarnation && version > slot.routed.0 {
                        slot.routed = (version, area);
                    }
                }
                Event::Wake(node) => {
                    let slot = match node {
                        Node::Coordinator(k) => &mut self.coordinators[k].wake_at,
                        Node::Agent(i) => &mut self.agents[i].wake_at,
                    };
                    if *slot == Some(self.now) {
                        *slot = None;
                        self.step_node(node, None);
                    }
                }
                Event::Planned { coordinator: k, incarnation, outcome } => {
                    let slot = &self.coordinators[k];
                    if incarnation == slot.incarnation && slot.machine.is_some() {
                        self.step_node(
                            Node::Coordinator(k),
                            Some(Payload::Coordinator(coord::Input::Planned(outcome))),
                        );
                    }
                }
                Event::Stranger => self.forge(),
                Event::Forged { to, payload } => self.deliver_forged(to, payload),
                Event::Fault(action) => {
                    if self.trace {
                        eprintln!("{:>6} fault {action:?}", (self.now - T0).as_millis());
                    }
                    self.apply_fault(action)
                }
            }
            // A lifelong fleet runs its whole settle bound: its robots are never all home.
            if self.lifelong.is_none() && self.now > faults_over && self.all_arrived() {
                break;
            }
        }
        if self.trace {
            for (k, c) in self.coordinators.iter().enumerate() {
                if let Some(m) = &c.machine {
                    eprintln!("end c{k}: errands held {:?}", m.stats().errands_held);
                }
            }
        }
        let ticks = self.history.last_tick();
        self.history.check_ticks(0, ticks);
        let missing = if self.lifelong.is_some() { Vec::new() } else { self.missing() };
        let arrived = missing.is_empty();
        let costs = (0..self.robots.len()).map(|i| self.history.cost(i, self.robots[i].goal)).collect();
        let errands = self.lifelong.is_some().then(|| {
            // A sender still counts while it runs and no robot moved by a newer coordinator's
            // word: robots refuse an outranked coordinator's errands, and the newer one's book
            // cannot know the ids it sent that nobody took.
            let newest = self.history.newest_epoch_followed();
            let live = |(k, incarnation): check::Sender| {
                let slot = &self.coordinators[k];
                slot.incarnation == incarnation
                    && slot.machine.as_ref().is_some_and(|m| newest.is_none_or(|e| m.epoch() >= e))
            };
            self.errand_log.finish(ticks, self.last_fault_tick, live, &mut self.history.violations)
        });
        if let Some(e) = errands {
            *self.faults.entry("errands-done").or_default() += e.done;
            *self.faults.entry("errands-dropped").or_default() += e.dropped;
        }
        if !arrived {
            self.history.violations.push(Violation {
                tick: ticks,
                kind: "not-arrived",
                message: format!(
                    "robots {missing:?} not at their goals {} ticks after the last fault",
                    self.settle_ticks
                ),
            });
        }
        let trajectories = (0..self.robots.len()).map(|i| self.history.trajectory(i)).collect();
        let epochs_followed = self.history.epochs_followed();
        SimOutcome {
            seed,
            robots: self.robots.len(),
            ticks,
            violations: self.history.violations,
            faults: self.faults,
            arrived,
            at_goal: self.robots.len() - missing.len(),
            costs,
            windows: self.windows,
            rejoins: self.rejoins.map(|r| RejoinCounts {
                in_fallback: r.in_fallback,
                not_rejoined: r.pending.len(),
                max_ms: r.latest.as_millis() as u64,
            }),
            regions: self.regions,
            peer_deliveries: self.peer_deliveries,
            region_deliveries: self.region_deliveries,
            trajectories,
            epochs_followed,
            errands,
        }
    }

    /// The map, with each robot's start (its id) and goal (a letter), for a trace.
    fn print_map(&self) {
        for y in 0..self.grid.height() {
            let row: String = (0..self.grid.width())
                .map(|x| {
                    let p = Pos::new(x, y);
                    if let Some(r) = self.robots.iter().find(|r| r.start == p) {
                        char::from_digit(r.id % 10, 10).unwrap_or('?')
                    } else if let Some(r) = self.robots.iter().find(|r| r.goal == p) {
                        char::from(b'a' + (r.id % 26) as u8)
                    } else if self.grid.is_free(p) {
                        '.'
                    } else {
                        '#'
                    }
                })
                .collect();
            eprintln!("map {row}");
        }
    }

    /// The stranger forges a message (while the faults last) and sends it on.
    fn forge(&mut self) {
        if self.now > self.stranger_until {
            return;
        }
        let Some(mut stranger) = self.stranger.take() else { return };
        let tick = (self.now.saturating_sub(self.tick_time(0)).as_millis() / TICK.as_millis()) as u64;
        let view = stranger::View {
            grid: &self.grid,
            tick,
            now_ms: self.now.as_millis() as u64,
            coordinator: self.coordinators[MAIN]
                .machine
                .as_ref()
                .map(|_| self.coordinators[MAIN].zid.as_str()),
            agents: (0..self.agents.len())
                .map(|i| {
                    let zid = if self.agents[i].machine.is_some() { self.agents[i].zid.as_str() } else { "" };
                    (zid, self.history.cell(i))
                })
                .collect(),
        };
        let forged = stranger.forge(&view);
        let (delay, pause) = (stranger.delay_ms(), stranger.pause_ms());
        self.stranger = Some(stranger);
        if let Some((to, payload)) = forged {
            self.push(self.now + ms(delay), Event::Forged { to, payload });
        }
        self.push(self.now + ms(pause), Event::Stranger);
    }

    /// A forged message reaches `to` (through the codec, as any other): its machine must drop
    /// it and count it as untrusted. One that reaches no running machine (down, cut off,
    /// stalled or frozen) is lost on the way.
    fn deliver_forged(&mut self, to: Target, payload: Payload) {
        let payload = match codec::through_wire(payload, self.encoding) {
            Ok(p) => p,
            Err(message) => {
                let tick = self.history.last_tick();
                self.history.violations.push(Violation { tick, kind: "codec", message });
                return;
            }
        };
        let described = format!("{payload:?}");
        let (before, after) = match (to, payload) {
            (Target::Agent(i), Payload::Agent(input)) => {
                let slot = &self.agents[i];
                if self.partitioned[i] || slot.stalled.is_some() {
                    return;
                }
                let Some(m) = slot.machine.as_ref() else { return };
                let before = m.stats().untrusted_dropped;
                self.step_agent(i, vec![input]);
                (before, self.agents[i].machine.as_ref().map_or(before, |m| m.stats().untrusted_dropped))
            }
            (Target::Coordinator, p @ Payload::Coordinator(_)) => {
                if self.coordinators[MAIN].frozen {
                    return;
                }
                let Some(m) = self.coordinators[MAIN].machine.as_ref() else { return };
                let before = m.stats().untrusted_dropped;
                self.step_node(Node::Coordinator(MAIN), Some(p));
                (
                    before,
                    self.coordinators[MAIN].machine.as_ref().map_or(before, |m| m.stats().untrusted_dropped),
                )
            }
            _ => return,
        };
        if after == before + 1 {
            self.count("forged");
        } else {
            let tick = self.history.last_tick();
            self.history.violations.push(Violation {
                tick,
                kind: "forged-taken",
                message: format!("{to:?} did not drop a forged message as untrusted: {described}"),
            });
        }
    }

    fn is_token(&self, p: &Payload) -> bool {
        matches!(p, Payload::Agent(agent::Input::PeerToken { .. } | agent::Input::CoordinatorToken { .. }))
    }
}

/// Simulate `seed`.
pub fn run_seed(seed: u64) -> SimOutcome {
    World::new(seed).run(seed)
}

/// Simulate `seed` with only what `coverage` adds (a pinned seed's run as it was pinned:
/// [`Coverage::CLASSIC`] for the seeds pinned before skew, strangers and JSON came in).
pub fn run_seed_with(seed: u64, coverage: Coverage) -> SimOutcome {
    World::with(seed, coverage).run(seed)
}

/// What a seed draws beyond its map, fleet, network, fault schedule, regions and planner, each
/// from a generator of its own, so a seed without them runs as it did before they came in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Coverage {
    /// Clock skew and drift per node ([`clock`]).
    pub clocks: bool,
    /// A stranger forging messages ([`stranger`]).
    pub stranger: bool,
    /// JSON instead of bincode for a quarter of the seeds ([`codec`]; bincode goes through the
    /// codec either way).
    pub json: bool,
    /// A MovingAI map with tens to hundreds of robots for one seed in [`maps::LARGE_EVERY`].
    pub large_maps: bool,
    /// A second coordinator beside the first on a fifth of the seeds.
    pub rival: bool,
    /// Token puts lost on a partition's heal ([`lost_tokens`]).
    pub lost_tokens: bool,
    /// A lifelong fleet on a quarter of the small-map seeds ([`lifelong`]).
    pub lifelong: bool,
}

impl Coverage {
    pub const ALL: Coverage = Coverage {
        clocks: true,
        stranger: true,
        json: true,
        large_maps: true,
        rival: true,
        lost_tokens: true,
        lifelong: true,
    };
    pub const CLASSIC: Coverage = Coverage {
        clocks: false,
        stranger: false,
        json: false,
        large_maps: false,
        rival: false,
        lost_tokens: false,
        lifelong: false,
    };
    /// All but the large maps and lifelong fleets: every seed on a small map, run to all home
    /// (what CI runs a thousand of; its lifelong seeds run apart, [`run_lifelong_seeds`]).
    pub const SMALL_MAPS: Coverage = Coverage { large_maps: false, lifelong: false, ..Coverage::ALL };
    /// Every seed on a small map, a quarter of them lifelong.
    pub const SMALL_MAPS_LIFELONG: Coverage = Coverage { large_maps: false, ..Coverage::ALL };
}

/// How [`run_fleet`] runs a map's fleet.
#[derive(Clone, Debug)]
pub struct FleetRun {
    pub seed: u64,
    pub regions: RegionGrid,
    /// Kill the coordinator at this tick, for good, so the robots finish in fallback.
    pub kill_at: Option<u64>,
    /// Start a new coordinator at this tick (after `kill_at`).
    pub restart_at: Option<u64>,
    /// The coordinator's window planner. With [`FleetPlanner::Qubo`] it plans with the
    /// coordinator's default settings (`PlannerConfig::default()`), as `qfleet-coordinator serve`
    /// does, but with no time budget, so a run stays deterministic.
    pub planner: FleetPlanner,
    /// Ticks after the last fault (or the start) within which every robot must arrive.
    pub settle_ticks: u64,
    /// Print the coordinator's log lines to stderr.
    pub log_coordinator: bool,
}

impl FleetRun {
    pub fn new(seed: u64, regions: RegionGrid) -> Self {
        FleetRun {
            seed,
            regions,
            kill_at: None,
            restart_at: None,
            planner: FleetPlanner::Classical,
            settle_ticks: SETTLE_TICKS,
            log_coordinator: false,
        }
    }
}

/// Simulate `robots` on `grid` on a clean network, as `run` says: a traffic measurement
/// ([`SimOutcome::peer_deliveries`] against the fleet size), the fallback's traffic (with a
/// kill), or whether the coordinator's windows bring a big fleet home.
pub fn run_fleet(grid: Grid, robots: Vec<RobotSpec>, run: &FleetRun) -> SimOutcome {
    let mut world = World::fleet(run.seed, grid, robots, run.regions);
    if run.planner != FleetPlanner::Classical {
        world.planner.kind = run.planner;
        world.planner.cfg = PlannerConfig { seed: run.seed, ..PlannerConfig::default() };
    }
    world.settle_ticks = run.settle_ticks;
    world.log_coordinator = run.log_coordinator;
    if let Some(tick) = run.kill_at {
        world.push(world.tick_time(tick), Event::Fault(FaultAction::KillCoordinator));
        world.last_fault_tick = tick;
    }
    if let Some(tick) = run.restart_at {
        world.push(world.tick_time(tick), Event::Fault(FaultAction::RestartCoordinator));
        world.last_fault_tick = world.last_fault_tick.max(tick);
    }
    world.run(run.seed)
}

/// Totals over many seeds.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub seeds: u64,
    pub ticks: u64,
    pub violations: u64,
    pub faults: BTreeMap<&'static str, u64>,
    pub failing: Vec<SimOutcome>,
    /// Seeds run with regions on.
    pub region_seeds: u64,
    pub peer_deliveries: u64,
    pub region_deliveries: u64,
    /// Seeds run as a lifelong fleet, and their errands.
    pub lifelong_seeds: u64,
    pub errands: ErrandCounts,
}

impl Summary {
    pub fn add(&mut self, o: SimOutcome) {
        self.seeds += 1;
        self.ticks += o.ticks;
        self.violations += o.violations.len() as u64;
        self.region_seeds += u64::from(o.regions.enabled());
        self.peer_deliveries += o.peer_deliveries;
        self.region_deliveries += o.region_deliveries;
        if let Some(e) = o.errands {
            self.lifelong_seeds += 1;
            self.errands.handed += e.handed;
            self.errands.taken += e.taken;
            self.errands.done += e.done;
            self.errands.dropped += e.dropped;
        }
        for (k, v) in &o.faults {
            *self.faults.entry(k).or_default() += v;
        }
        if !o.ok() {
            self.failing.push(o);
        }
    }

    /// The one-line JSON summary `qfleet-scenario simulate` ends with.
    pub fn json(&self) -> serde_json::Value {
        let faults: serde_json::Map<String, serde_json::Value> = FAULT_KINDS
            .iter()
            .map(|k| (k.to_string(), self.faults.get(k).copied().unwrap_or(0).into()))
            .collect();
        let mut v = serde_json::json!({
            "seeds": self.seeds,
            "ticks": self.ticks,
            "violations": self.violations,
            "faults": faults,
            "region_seeds": self.region_seeds,
            "peer_deliveries": self.peer_deliveries,
            "region_deliveries": self.region_deliveries,
            "lifelong_seeds": self.lifelong_seeds,
            "errands": self.errands,
        });
        if let Some(first) = self.failing.iter().map(|o| o.seed).min() {
            v["first_failing_seed"] = first.into();
        }
        v
    }
}

/// Run seeds `first..first + count`.
pub fn run_seeds(first: u64, count: u64) -> Summary {
    run_seeds_with(first, count, Coverage::ALL)
}

/// Run seeds `first..first + count` with what `coverage` adds.
pub fn run_seeds_with(first: u64, count: u64, coverage: Coverage) -> Summary {
    let mut summary = Summary::default();
    for seed in first..first + count {
        summary.add(run_seed_with(seed, coverage));
    }
    summary
}

/// Run `run` for each of `seeds` on `threads` threads (at least one), the outcomes in seed
/// order whatever the thread count, without their trajectories (a summary needs none, and a
/// long soak would hold them all). No seed is started once `stop` says so.
pub fn run_seeds_on_threads(
    seeds: &[u64],
    threads: usize,
    stop: impl Fn() -> bool + Sync,
    run: impl Fn(u64) -> SimOutcome + Sync,
) -> Vec<SimOutcome> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                while let Some(&seed) = seeds.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed)) {
                    if stop() {
                        break;
                    }
                    let mut outcome = run(seed);
                    outcome.trajectories = Vec::new();
                    results.lock().unwrap_or_else(|p| p.into_inner()).push(outcome);
                }
            });
        }
    });
    let mut outcomes = results.into_inner().unwrap_or_else(|p| p.into_inner());
    outcomes.sort_by_key(|o| o.seed);
    outcomes
}

/// Run the first `count` lifelong seeds from `first` on (small maps, every other coverage on)
/// on `threads` threads; the seeds in `skip` (open findings) are passed over and not counted.
/// The summary does not depend on the thread count.
pub fn run_lifelong_seeds(first: u64, count: u64, skip: &[u64], threads: usize) -> Summary {
    let seeds: Vec<u64> = (first..)
        .filter(|&s| !skip.contains(&s) && World::with(s, Coverage::SMALL_MAPS_LIFELONG).lifelong.is_some())
        .take(count as usize)
        .collect();
    let outcomes =
        run_seeds_on_threads(&seeds, threads, || false, |s| run_seed_with(s, Coverage::SMALL_MAPS_LIFELONG));
    let mut summary = Summary::default();
    for o in outcomes {
        summary.add(o);
    }
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seeds with a stranger among the first `n`.
    fn stranger_seeds(n: u64) -> Vec<u64> {
        (0..n).filter(|&s| Stranger::random(s).is_some()).collect()
    }

    #[test]
    fn forgeries_are_dropped_and_counted() {
        let seeds = stranger_seeds(30);
        assert!(seeds.len() >= 5, "{seeds:?}");
        let forged: u64 = seeds
            .iter()
            .map(|&s| {
                let o = run_seed(s);
                assert!(o.ok(), "seed {s}: {:?}", o.violations.first());
                o.faults.get("forged").copied().unwrap_or(0)
            })
            .sum();
        assert!(forged > 50, "{forged} forgeries dropped");
    }

    #[test]
    fn a_forgery_a_machine_follows_is_caught() {
        // Forgeries naming live tokens, with no sender to tell them by: the machines take some
        // (a heartbeat, a plan, a state), and the world reports each one.
        let taken: usize = stranger_seeds(30)
            .into_iter()
            .map(|s| {
                let mut world = World::new(s);
                if let Some(stranger) = world.stranger.as_mut() {
                    stranger.unsourced = true;
                }
                world.run(s).violations.iter().filter(|v| v.kind == "forged-taken").count()
            })
            .sum();
        assert!(taken > 0, "no forgery was taken");
    }

    #[test]
    fn robots_follow_a_second_coordinator_and_back() {
        // Seeds with a second coordinator: the robots took its newer epoch while the first
        // still ran (and the first's again once it restarted), and kept every invariant.
        let mut switched = 0;
        for seed in 0..60 {
            let o = run_seed(seed);
            if o.faults.contains_key("second-coordinator") {
                assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
                switched += usize::from(o.epochs_followed >= 2);
            }
        }
        assert!(switched >= 2, "{switched} seeds moved by both coordinators");
    }

    #[test]
    fn a_classic_seed_runs_as_before_the_coverage() {
        // A seed with skewed clocks, a stranger or JSON runs differently from its classic self,
        // and the classic run does not draw them.
        let seed = (0..100)
            .find(|&s| Clocks::random(s, 8).skewed() > 0 && Stranger::random(s).is_some())
            .unwrap_or(0);
        let classic = run_seed_with(seed, Coverage::CLASSIC);
        for kind in ["clock-skew", "forged", "json-codec", "second-coordinator", "large-map"] {
            assert!(!classic.faults.contains_key(kind), "seed {seed}: {:?}", classic.faults);
        }
        let full = run_seed(seed);
        assert!(
            full.faults.contains_key("clock-skew") && full.faults.contains_key("forged"),
            "{:?}",
            full.faults
        );
    }
}
