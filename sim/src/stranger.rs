//! A stranger on the fleet's network: a session that holds no token of the fleet and forges
//! heartbeats, plans, relays, states and intents, some naming made-up session ids, some naming
//! the live tokens of the coordinator and the robots. Every forged message must be dropped and
//! counted by the machine it reaches (its `untrusted_dropped`), never followed; the world checks
//! that on every delivery.
//!
//! A forgery that names a live token is told apart only by the sender the transport reports
//! (the machines' `source`), so those go with the stranger's own session id as their source;
//! the fleet's Zenoh build reports none, and there only the access policy of a secured fleet
//! keeps a stranger from publishing on the fleet's keys.

use crate::Payload;
use qfleet_agent::machine as agent;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::wire::{
    FleetStatesMsg, HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, to_wire_pos,
};
use qfleet_coordinator::machine as coord;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;

/// The session id the stranger's messages come from.
pub const STRANGER_ZID: &str = "stranger";

/// What the stranger sees of the fleet when it forges a message.
pub struct View<'a> {
    pub grid: &'a Grid,
    /// The fleet's current tick, as a bystander reckons it.
    pub tick: u64,
    /// Unix ms now (what a forged epoch is made of).
    pub now_ms: u64,
    /// The live coordinator's session id, if any.
    pub coordinator: Option<&'a str>,
    /// Each robot's agent session id (empty while it is down) and cell.
    pub agents: Vec<(&'a str, Pos)>,
}

/// Where a forged message goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    Coordinator,
    Agent(usize),
}

/// The stranger of a seed.
pub struct Stranger {
    rng: Xoshiro256PlusPlus,
    forged: u64,
    /// Send forgeries naming live tokens with no source, as this Zenoh build delivers every
    /// message: nothing then tells them from the members' own (what the world's check must
    /// catch; only the access policy of a secured fleet stops that stranger).
    pub unsourced: bool,
}

impl Stranger {
    /// The stranger of `seed`, on a third of the seeds, with a generator of its own (so the
    /// seed's other draws stay those of a run without it). `QFLEET_SIM_STRANGER=off` keeps it
    /// away from every seed.
    pub fn random(seed: u64) -> Option<Self> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7374_7261_6e67_6521);
        if !rng.random_bool(1.0 / 3.0) || std::env::var_os("QFLEET_SIM_STRANGER").is_some_and(|v| v == "off")
        {
            return None;
        }
        Some(Stranger { rng, forged: 0, unsourced: false })
    }

    /// The stranger a scenario lets in (`forge`), on the network of `seed`.
    pub fn scripted(seed: u64) -> Self {
        let rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7363_7269_7074_6564);
        Stranger { rng, forged: 0, unsourced: false }
    }

    /// The delay until its next forgery, in ms.
    pub fn pause_ms(&mut self) -> u64 {
        self.rng.random_range(20..=400)
    }

    /// The network's delay of one forged message, in ms.
    pub fn delay_ms(&mut self) -> u64 {
        self.rng.random_range(1..=60)
    }

    /// A session id to name: a live one (`live`, if there is one) for half of the forgeries,
    /// else a made-up one; with the source the transport reports for it.
    fn name(&mut self, live: Option<&str>) -> (String, Option<String>) {
        match live.filter(|z| !z.is_empty()) {
            Some(z) if self.rng.random_bool(0.5) => {
                (z.to_string(), (!self.unsourced).then(|| STRANGER_ZID.to_string()))
            }
            _ => {
                self.forged += 1;
                (format!("forged.{}", self.forged), None)
            }
        }
    }

    fn free_cell(&mut self, grid: &Grid) -> Pos {
        loop {
            let p = Pos::new(self.rng.random_range(0..grid.width()), self.rng.random_range(0..grid.height()));
            if grid.is_free(p) {
                return p;
            }
        }
    }

    /// A legal-looking path of `len` cells from `from` (what a real plan could say).
    fn walk(&mut self, grid: &Grid, from: Pos, len: usize) -> Vec<[u32; 2]> {
        let mut path = vec![from];
        for _ in 1..len {
            let here = path[path.len() - 1];
            let next: Vec<Pos> = grid.moves(grid.index(here)).map(|c| grid.pos(c)).collect();
            path.push(next[self.rng.random_range(0..next.len())]);
        }
        path.into_iter().map(to_wire_pos).collect()
    }

    /// One forged message, its target and the payload as the target's driver would hand it on.
    pub(crate) fn forge(&mut self, view: &View) -> Option<(Target, Payload)> {
        let n = view.agents.len();
        if n < 2 {
            return None;
        }
        let to = self.rng.random_range(0..n);
        // A robot other than the target, for states and intents (an agent ignores its own).
        let other = (to + self.rng.random_range(1..n)) % n;
        let tick = view.tick + self.rng.random_range(0..3);
        let epoch = view.now_ms + self.rng.random_range(1..10_000);
        let forged_state = |s: &mut Self, robot: usize, name: String| {
            let mut msg = StateMsg::new(
                robot as u32,
                tick,
                to_wire_pos(s.free_cell(view.grid)),
                to_wire_pos(view.agents[robot].1),
            );
            msg.agent = name;
            msg.mode = Mode::Fallback;
            msg
        };
        let forgery = match self.rng.random_range(0..7) {
            0 => {
                let (coordinator, source) = self.name(view.coordinator);
                let msg = HeartbeatMsg { v: WIRE_VERSION, tick, epoch, robots: n as u32, coordinator };
                (Target::Agent(to), Payload::Agent(agent::Input::Heartbeat { msg, source }))
            }
            1 => {
                let (coordinator, source) = self.name(view.coordinator);
                let path = self.walk(view.grid, view.agents[to].1, 6);
                let msg = PlanMsg {
                    v: WIRE_VERSION,
                    robot: to as u32,
                    window: tick,
                    epoch,
                    coordinator,
                    start_tick: tick + 1,
                    path,
                };
                (Target::Agent(to), Payload::Agent(agent::Input::Plan { msg, source }))
            }
            2 => {
                let (coordinator, source) = self.name(view.coordinator);
                let (agent_name, _) = self.name(Some(view.agents[other].0));
                let states = vec![forged_state(self, other, agent_name)];
                let msg = Arc::new(FleetStatesMsg { v: WIRE_VERSION, tick, epoch, coordinator, states });
                (Target::Agent(to), Payload::Agent(agent::Input::RelayedStates { msg, source }))
            }
            3 => {
                let (name, source) = self.name(Some(view.agents[other].0));
                let msg = forged_state(self, other, name);
                (Target::Agent(to), Payload::Agent(agent::Input::PeerState { msg, source }))
            }
            4 => {
                let (msg, source) = self.intent(view, other, tick, u64::MAX);
                (Target::Agent(to), Payload::Agent(agent::Input::PeerIntent { msg, source }))
            }
            5 => {
                let (name, source) = self.name(Some(view.agents[other].0));
                let msg = forged_state(self, other, name);
                let encoding = qfleet_common::wire::Encoding::Bincode;
                (Target::Coordinator, Payload::Coordinator(coord::Input::State { msg, encoding, source }))
            }
            _ => {
                let (msg, source) = self.intent(view, other, tick, 1);
                (Target::Coordinator, Payload::Coordinator(coord::Input::Intent { msg, source }))
            }
        };
        Some(forgery)
    }

    /// A forged fallback intent of `robot` from `tick`, with the source it goes with.
    fn intent(&mut self, view: &View, robot: usize, tick: u64, priority: u64) -> (IntentMsg, Option<String>) {
        let (agent, source) = self.name(Some(view.agents[robot].0));
        let path = self.walk(view.grid, view.agents[robot].1, 4);
        let msg = IntentMsg { v: WIRE_VERSION, robot: robot as u32, start_tick: tick, path, agent, priority };
        (msg, source)
    }
}
