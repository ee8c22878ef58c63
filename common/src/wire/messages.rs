//! The fleet's message types, one struct per key expression, with a schema version field `v`.
//!
//! Field names and value shapes are the public protocol: a plain Zenoh client in any language
//! can join a fleet by sending these as JSON. Coordinates are `[x, y]` as in MovingAI.

use crate::grid::Pos;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The schema version every message carries in `v`; a message with another version is dropped.
pub const WIRE_VERSION: u32 = 1;

/// A message the codec can carry: serde both ways, and a version it can be checked against.
pub trait WireMessage: Serialize + DeserializeOwned {
    /// A short name for logs and errors (`"state"`, `"plan"`, ...).
    const KIND: &'static str;
    /// The schema version this message claims.
    fn version(&self) -> u32;
}

/// What a robot is doing, as reported in its state.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Following the coordinator's window plans.
    Centralized,
    /// The coordinator is silent: finishing its committed window or planning locally.
    Fallback,
    /// At its goal, staying there.
    Arrived,
}

/// `robot/{id}/state`: published by each agent every tick and at once on a mode change. With
/// regions on, on `robot/{id}/state/{rx}_{ry}` (the region of its cell, regions of side
/// `--region-size`) except every few ticks (a beacon); a client that always uses the plain key
/// is heard by every agent.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StateMsg {
    pub v: u32,
    pub robot: u32,
    /// The global tick this state describes.
    pub tick: u64,
    pub pos: [u32; 2],
    pub goal: [u32; 2],
    pub mode: Mode,
    /// The coordinator window the robot is executing, if any.
    pub plan_window: Option<u64>,
    /// The Zenoh session id of the agent, as in its liveliness token `alive/robot/{id}/{zid}`;
    /// a state that names no live token of its robot is dropped.
    #[serde(default)]
    pub agent: String,
    /// In fallback: the `start_tick` of the intent the robot follows (`None`: none, it waits).
    #[serde(default)]
    pub intent_start: Option<u64>,
    /// In a lifelong run: the errand the robot is on (its `goal` is the errand's cell), `None`
    /// when it has none. A coordinator that starts while the fleet runs learns each robot's
    /// errand from this.
    #[serde(default)]
    pub errand: Option<u64>,
    /// In a lifelong run: the last errand the robot finished; the first state naming it is of
    /// the tick the robot stood on the errand's cell.
    #[serde(default)]
    pub errand_done: Option<u64>,
}

/// `robot/{id}/plan`: one committed window for one robot, from the coordinator.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PlanMsg {
    pub v: u32,
    pub robot: u32,
    pub window: u64,
    /// The coordinator's epoch; agents ignore plans from an older epoch.
    pub epoch: u64,
    /// The coordinator's Zenoh session id, as in its token `coordinator/alive/{zid}`.
    #[serde(default)]
    pub coordinator: String,
    /// The tick at which the robot is at `path[0]`; `path[i]` is its cell at `start_tick + i`.
    pub start_tick: u64,
    pub path: Vec<[u32; 2]>,
}

impl StateMsg {
    /// A centralised robot's state at `tick` with no plan, agent, intent or errand named: what
    /// tests and simple clients fill in from.
    pub fn new(robot: u32, tick: u64, pos: [u32; 2], goal: [u32; 2]) -> Self {
        StateMsg {
            v: WIRE_VERSION,
            robot,
            tick,
            pos,
            goal,
            mode: Mode::Centralized,
            plan_window: None,
            agent: String::new(),
            intent_start: None,
            errand: None,
            errand_done: None,
        }
    }
}

/// `robot/{id}/errand`: the coordinator sends a robot of a lifelong run its next errand, and
/// sends it again every tick until the robot's state names it (a lost message costs a tick).
/// Trusted as a plan is: it must name a coordinator with a live token, of an epoch the agent
/// takes. An agent takes an errand only when it has none open and the id is newer than the
/// last it finished, so a resent or replayed errand is never done twice.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ErrandMsg {
    pub v: u32,
    pub robot: u32,
    /// The errand's id: its index in the fleet's task stream, so errand `k` is the same cell
    /// whichever coordinator hands it out.
    pub errand: u64,
    /// The cell to go to; it becomes the robot's goal.
    pub cell: [u32; 2],
    /// The coordinator's tick when it handed the errand out.
    pub tick: u64,
    /// The coordinator's epoch; agents ignore errands from an older epoch.
    pub epoch: u64,
    /// The coordinator's Zenoh session id, as in its token `coordinator/alive/{zid}`.
    #[serde(default)]
    pub coordinator: String,
}

/// `robot/{id}/intent` (or `robot/{id}/intent/{rx}_{ry}`, its region's key): the path an agent
/// in fallback will follow, for its peers to avoid.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct IntentMsg {
    pub v: u32,
    pub robot: u32,
    /// The tick at which the robot is at `path[0]`.
    pub start_tick: u64,
    pub path: Vec<[u32; 2]>,
    /// The agent's Zenoh session id, as in its liveliness token.
    #[serde(default)]
    pub agent: String,
    /// How much the intent counts against its peers' when they conflict (higher wins): the
    /// robots in fallback give way by it. 0, the least, for a robot at its goal.
    #[serde(default)]
    pub priority: u64,
}

/// `coordinator/heartbeat`: the coordinator's clock, published every tick.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct HeartbeatMsg {
    pub v: u32,
    pub tick: u64,
    pub epoch: u64,
    /// How many robots the coordinator currently plans for.
    pub robots: u32,
    /// The coordinator's Zenoh session id, as in its token `coordinator/alive/{zid}`; agents
    /// take a clock or an epoch only from a heartbeat naming a live token.
    #[serde(default)]
    pub coordinator: String,
}

/// `coordinator/states`: the latest state of every robot the coordinator plans for, as that
/// robot sent it, relayed once a tick, as soon as that tick's states are in (at most a quarter
/// tick after it began). While the coordinator leads, this one
/// message tells an agent where every robot was a tick or two ago, so it needs no beacons from
/// the robots outside its region area (n messages a tick for each agent) to bound where they
/// can be: it hears its neighbourhood directly and the rest of the fleet through the relay.
/// An agent takes the relay only from the coordinator it follows, and each relayed state only
/// if it names a live token of its robot, as for a state heard directly.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FleetStatesMsg {
    pub v: u32,
    /// The coordinator's tick when it relayed these.
    pub tick: u64,
    pub epoch: u64,
    /// The coordinator's Zenoh session id, as in its token `coordinator/alive/{zid}`.
    pub coordinator: String,
    pub states: Vec<StateMsg>,
}

/// `traffic/{zid}`: the states and intents that the robots of one agent process (Zenoh
/// session `zid`) sent within a few milliseconds of each other, in one message. A process that
/// runs many robots sends these instead of one message per robot and key: every receiver pays
/// Zenoh's per-message cost once per process instead of once per robot (450 robots in nine
/// processes made about 5 000 deliveries a tick, most of the machine). Each entry keeps the
/// region key it stands for, so a receiver hands it to the robots that listen to that region
/// (`None`: the plain key, every robot), and is trusted, or not, as if it came on that key.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrafficMsg {
    pub v: u32,
    /// The sending agent's Zenoh session id; every entry names it as its `agent`.
    pub agent: String,
    #[serde(default)]
    pub states: Vec<Routed<StateMsg>>,
    #[serde(default)]
    pub intents: Vec<Routed<IntentMsg>>,
}

impl TrafficMsg {
    /// Why this batch, received on a key naming session `keyed`, is dropped whole, if it is:
    /// its body names another agent than its key.
    pub fn refusal(&self, keyed: Option<&str>) -> Option<String> {
        (keyed != Some(self.agent.as_str()))
            .then(|| format!("the batch names agent `{}`, not its key's", self.agent))
    }

    /// Why an entry of schema version `v` naming agent `named` is dropped from this batch, if
    /// it is: every entry names the batch's own agent and, like a message on its own key, has
    /// the wire's version (the codec checks only the batch's own `v`).
    pub fn entry_refusal(&self, named: &str, v: u32) -> Option<String> {
        if v != WIRE_VERSION {
            return Some(format!("an entry of schema version {v} in a batch of version {WIRE_VERSION}"));
        }
        (named != self.agent)
            .then(|| format!("an entry names agent `{named}` in a batch of `{}`", self.agent))
    }
}

/// One message of a [`TrafficMsg`] and the region key it would have gone on alone.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Routed<T> {
    /// `[rx, ry]` of the region key, `None` for the plain key.
    pub region: Option<[u32; 2]>,
    pub msg: T,
}

/// The reply of the `map` queryable: the grid as MovingAI rows (`.` free, `@` blocked).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct MapMsg {
    pub v: u32,
    pub width: u32,
    pub height: u32,
    pub rows: Vec<String>,
}

macro_rules! wire_message {
    ($ty:ty, $kind:literal) => {
        impl WireMessage for $ty {
            const KIND: &'static str = $kind;
            fn version(&self) -> u32 {
                self.v
            }
        }
    };
}

wire_message!(StateMsg, "state");
wire_message!(PlanMsg, "plan");
wire_message!(ErrandMsg, "errand");
wire_message!(IntentMsg, "intent");
wire_message!(HeartbeatMsg, "heartbeat");
wire_message!(FleetStatesMsg, "fleet-states");
wire_message!(MapMsg, "map");
wire_message!(TrafficMsg, "traffic");

/// A grid position as the wire's `[x, y]`.
pub fn to_wire_pos(p: Pos) -> [u32; 2] {
    [p.x, p.y]
}

/// The wire's `[x, y]` as a grid position.
pub fn from_wire_pos(p: [u32; 2]) -> Pos {
    Pos::new(p[0], p[1])
}
