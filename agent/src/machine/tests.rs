//! The agent machine as a whole: inputs in, outputs and moves out, a few robots stepped together.

use super::*;
use crate::priority::Priority;

const TICK: Duration = Duration::from_millis(100);
const T0: Duration = Duration::from_millis(1_700_000_000_000);
const EPOCH: u64 = 1_700_000_000_000;

fn agent(regions: RegionGrid) -> Agent {
    let settings = AgentSettings {
        id: 0,
        start: Pos::new(2, 2),
        goal: Pos::new(12, 2),
        start_time: 0,
        timing: FleetTiming::with_tick(TICK),
        clock_origin_ms: None,
        zid: "a0".into(),
        fleet: Vec::new(),
        regions,
        epoch_floor: None,
    };
    Agent::new(settings, Arc::new(Grid::open(20, 20)), PlannerConfig::default())
}

/// Just after tick `k` starts.
fn peer(a: &Agent, robot: u32) -> &super::peers::Peer {
    a.peers.get(robot).expect("a known peer")
}

fn at(k: u64, micros: u64) -> Duration {
    T0 + TICK * k as u32 + Duration::from_micros(micros)
}

fn heartbeat(k: u64) -> Input {
    beat(k, EPOCH, "c")
}

fn beat(k: u64, epoch: u64, coordinator: &str) -> Input {
    let msg = HeartbeatMsg { v: WIRE_VERSION, tick: k, epoch, robots: 2, coordinator: coordinator.into() };
    Input::Heartbeat { msg, source: None }
}

fn errand(id: u64, cell: [u32; 2], coordinator: &str) -> Input {
    let msg = ErrandMsg {
        v: WIRE_VERSION,
        robot: 0,
        errand: id,
        cell,
        tick: 3,
        epoch: EPOCH,
        coordinator: coordinator.into(),
    };
    Input::Errand { msg, source: None }
}

fn last_state(out: &[Output]) -> Option<StateMsg> {
    out.iter().rev().find_map(|o| match o {
        Output::State(s, _) => Some(s.clone()),
        _ => None,
    })
}

/// An agent with regions off that has heard coordinator "c" for ticks 1 to `k`.
fn led_for(k: u64) -> Agent {
    let mut a = agent(RegionGrid::off());
    a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
    for t in 1..=k {
        a.step(at(t, 1), heartbeat(t));
    }
    a
}

fn states(out: &[Output]) -> Vec<(u64, Option<Region>)> {
    out.iter()
        .filter_map(|o| match o {
            Output::State(s, r) => Some((s.tick, *r)),
            _ => None,
        })
        .collect()
}

fn logs(out: &[Output]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match o {
            Output::Log { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect()
}

fn peer_state(robot: u32, tick: u64, pos: [u32; 2], agent: &str) -> StateMsg {
    StateMsg {
        v: WIRE_VERSION,
        robot,
        tick,
        pos,
        goal: [0, 0],
        mode: Mode::Centralized,
        plan_window: None,
        agent: agent.into(),
        intent_start: None,
        errand: None,
        errand_done: None,
    }
}

fn relay(k: u64, coordinator: &str, states: Vec<StateMsg>) -> Input {
    let msg =
        FleetStatesMsg { v: WIRE_VERSION, tick: k, epoch: EPOCH, coordinator: coordinator.into(), states };
    Input::RelayedStates { msg: Arc::new(msg), source: None }
}

/// A corridor along row 1 of a `width` x 2 map, with one pocket above it at `pocket`.
fn corridor(width: u32, pocket: u32) -> Grid {
    let mut grid = Grid::open(width, 2);
    for x in (0..width).filter(|&x| x != pocket) {
        grid.set_free(Pos::new(x, 0), false);
    }
    grid
}

/// Robots `(start, goal)` with no coordinator on a shared clock: they fall back and plan
/// among themselves from the start.
fn fleet_without_coordinator(grid: Grid, robots: &[(Pos, Pos)]) -> Vec<Agent> {
    fleet_with_clocks(grid, robots, &vec![0; robots.len()])
}

/// As [`fleet_without_coordinator`], robot `i`'s clock running `behind_ms[i]` behind.
fn fleet_with_clocks(grid: Grid, robots: &[(Pos, Pos)], behind_ms: &[u64]) -> Vec<Agent> {
    let grid = Arc::new(grid);
    let fleet: Vec<Sighting> = robots
        .iter()
        .enumerate()
        .map(|(i, &(start, _))| Sighting { robot: i as u32, cell: start, tick: 0 })
        .collect();
    let mut agents: Vec<Agent> = robots
        .iter()
        .enumerate()
        .map(|(i, &(start, goal))| {
            let settings = AgentSettings {
                id: i as u32,
                start,
                goal,
                start_time: 0,
                timing: FleetTiming::with_tick(TICK),
                clock_origin_ms: Some(EPOCH + behind_ms[i]),
                zid: format!("a{i}"),
                fleet: fleet.clone(),
                regions: RegionGrid::off(),
                epoch_floor: None,
            };
            Agent::new(settings, grid.clone(), PlannerConfig::default())
        })
        .collect();
    for (i, a) in agents.iter_mut().enumerate() {
        for j in (0..robots.len()).filter(|&j| j != i) {
            a.step(T0, Input::PeerToken { robot: j as u32, zid: format!("a{j}"), alive: true });
        }
    }
    agents
}

/// Run `agents` for `ticks` ticks, every message reaching every other agent at once; the
/// cells of every robot at every tick.
fn run_fleet(agents: &mut [Agent], ticks: u64) -> Vec<Vec<Pos>> {
    let mut cells: Vec<Vec<Pos>> = agents.iter().map(|a| vec![a.pos()]).collect();
    for k in 0..=ticks {
        for micros in [1, 10_000, 20_000, 30_000] {
            let now = at(k, micros);
            let mut mail: Vec<(usize, Input)> = (0..agents.len()).map(|i| (i, Input::Wake)).collect();
            while let Some((i, input)) = mail.pop() {
                for out in agents[i].step(now, input) {
                    let message = |j: usize| {
                        match &out {
                            Output::State(m, _) => Some(Input::PeerState { msg: m.clone(), source: None }),
                            Output::Intent(m, _) => Some(Input::PeerIntent { msg: m.clone(), source: None }),
                            _ => None,
                        }
                        .map(|input| (j, input))
                    };
                    mail.extend((0..agents.len()).filter(|&j| j != i).filter_map(message));
                }
            }
        }
        for (i, a) in agents.iter().enumerate() {
            cells[i].push(a.pos());
        }
    }
    cells
}

/// The executed cells pass the plan checker: no two robots on one cell at one tick, none
/// swapping cells, one cell a tick at most, never an obstacle.
fn assert_safe(grid: &Grid, cells: &[Vec<Pos>]) {
    let report = qfleet_common::checker::check_window(grid, cells);
    assert!(report.feasible, "{}", report.summary(5));
}

/// The `intake` part.
mod intake {
    use super::*;

    #[test]
    fn a_clock_from_the_origin_hint_yields_to_the_first_heartbeat() {
        // The hint read on a clock 900 ms fast (its ticks 9 ahead) or slow (9 behind).
        for hint in [EPOCH - 900, EPOCH + 900] {
            let settings =
                AgentSettings { clock_origin_ms: Some(hint), ..agent(RegionGrid::off()).settings().clone() };
            let mut a = Agent::new(settings, Arc::new(Grid::open(20, 20)), PlannerConfig::default());
            a.step(at(20, 0), Input::CoordinatorToken { zid: "c".into(), alive: true });
            for k in 20..=35 {
                a.step(at(k, 5_000), heartbeat(k));
            }
            assert_eq!(
                a.last_tick(),
                Some(35),
                "hint {}: on the coordinator's tick",
                i128::from(hint) - i128::from(EPOCH)
            );
        }
    }

    #[test]
    fn an_errand_is_taken_from_the_trusted_coordinator_only_done_on_its_cell_and_never_twice() {
        let mut a = led_for(3);
        a.step(at(3, 10), errand(5, [2, 3], "forger"));
        assert_eq!((a.stats().untrusted_dropped, a.settings().goal), (1, Pos::new(12, 2)));
        a.step(at(3, 20), errand(5, [25, 3], "c"));
        assert_eq!(a.stats().messages_dropped, 1, "a cell off the map is dropped");
        // An errand on the robot's own cell: taken, and done at the next tick it stands there.
        a.step(at(3, 30), errand(5, [2, 2], "c"));
        assert_eq!((a.errand, a.settings().goal), (Some(5), Pos::new(2, 2)));
        a.step(at(3, 40), errand(6, [2, 3], "c"));
        assert_eq!((a.errand, a.stats().errands_ignored), (Some(5), 1), "one errand at a time");
        let out = a.step(at(4, 1), heartbeat(4));
        let s = last_state(&out).unwrap_or_else(|| panic!("no state at tick 4: {out:?}"));
        assert_eq!((s.tick, s.errand, s.errand_done, s.pos), (4, None, Some(5), [2, 2]));
        a.step(at(4, 10), errand(5, [2, 2], "c"));
        assert_eq!((a.errand, a.stats().errands_ignored), (None, 2), "an errand done is never taken again");
        a.step(at(4, 20), errand(6, [2, 3], "c"));
        assert_eq!((a.errand, a.settings().goal), (Some(6), Pos::new(2, 3)));
        let out = a.step(at(5, 1), heartbeat(5));
        let s = last_state(&out).unwrap_or_else(|| panic!("no state at tick 5: {out:?}"));
        assert_eq!((s.errand, s.errand_done, s.goal), (Some(6), Some(5), [2, 3]));
        assert_eq!((a.stats().errands_taken, a.stats().errands_done), (2, 1));
    }

    /// Ids do not rise for a robot: an errand below the last one done, never done, is taken.
    #[test]
    fn an_errand_below_the_last_done_is_taken_unless_it_was_done() {
        let mut a = led_for(3);
        a.step(at(3, 10), errand(7, [2, 2], "c"));
        a.step(at(4, 1), heartbeat(4));
        assert_eq!(a.stats().errands_done, 1, "errand 7 done on the robot's own cell");
        a.step(at(4, 10), errand(7, [2, 2], "c"));
        assert_eq!((a.errand, a.stats().errands_ignored), (None, 1), "done: never again");
        a.step(at(4, 20), errand(3, [2, 3], "c"));
        assert_eq!((a.errand, a.settings().goal), (Some(3), Pos::new(2, 3)));
    }

    /// 20 000 garbage payloads and forged heartbeats over 30 s, 660 a tick, while the agent
    /// follows its coordinator: every one is counted, a handful of log lines say so, and the
    /// robot stays with the coordinator.
    #[test]
    fn a_flood_of_garbage_costs_counters_not_log_lines() {
        let mut a = led_for(4);
        let mut lines = Vec::new();
        let n = 20_000u64;
        let mut beaten = 4;
        for i in 0..n {
            let now = at(5, 0) + Duration::from_micros(i * 30_000_000 / n);
            let k = ((now - T0).as_micros() / TICK.as_micros()) as u64;
            if k > beaten {
                beaten = k;
                lines.extend(logs(&a.step(now, heartbeat(k))));
            }
            let input = match i % 4 {
                0 => Input::Dropped(Dropped {
                    key: "qfleet/f/robot/1/state".into(),
                    reason: format!("garbage {i}"),
                }),
                // A heartbeat of a stranger without a token.
                1 => beat(k, EPOCH, "stranger"),
                // A forged heartbeat naming the live coordinator, of an epoch an hour ahead.
                2 => beat(k, EPOCH + 3_600_000, "c"),
                _ => Input::Dropped(Dropped {
                    key: "qfleet/f/coordinator/heartbeat".into(),
                    reason: "truncated".into(),
                }),
            };
            lines.extend(logs(&a.step(now, input)));
        }
        assert!(!a.in_fallback(), "the coordinator was heard all along");
        // Ten seconds on, the last summaries are due.
        lines.extend(logs(&a.step(at(400, 0), Input::Wake)));
        let stats = a.stats();
        assert_eq!(stats.messages_dropped, n / 2);
        assert_eq!(stats.untrusted_dropped, n / 4);
        assert_eq!(stats.epochs_refused, n / 4);
        let dropped: Vec<&String> = lines
            .iter()
            .filter(|l| l.contains("dropped") || l.contains("refused") || l.contains("ignored"))
            .collect();
        // One line per kind at once, then one per kind per 10 s: 3 kinds over 30 s and the tail.
        assert!(dropped.len() <= 3 * 5, "{} lines: {dropped:#?}", dropped.len());
    }

    #[test]
    fn heartbeats_read_late_keep_the_robot_with_the_coordinator_and_leave_the_clock_alone() {
        let mut a = led_for(4);
        // From here every heartbeat is read 250 ms late (a starved agent, a slow link): more
        // than the clock bound, less than the silence.
        for k in 5..=40 {
            let read = at(k, 250_000);
            a.step(read, Input::Wake);
            a.step(read, heartbeat(k));
        }
        assert!(!a.in_fallback(), "late heartbeats count as the coordinator at work");
        let stats = a.stats();
        assert_eq!(stats.clock_jumps_refused, 0);
        assert_eq!(stats.stale_heartbeats, 0);
        // Read at 40 ticks + 250 ms: tick 42 on the first heartbeats' clock (40 on a moved one).
        assert_eq!(stats.final_tick, Some(42), "the clock stayed where the first heartbeats put it");
        // A new coordinator whose heartbeats are read late is taken, on the running clock.
        let next = |k: u64| {
            let msg = HeartbeatMsg {
                v: WIRE_VERSION,
                tick: k,
                epoch: EPOCH + 5_000,
                robots: 2,
                coordinator: "c".into(),
            };
            Input::Heartbeat { msg, source: None }
        };
        a.step(at(41, 250_000), next(41));
        assert_eq!(a.epoch(), Some(EPOCH + 5_000));
        // One read a whole second late no longer shows the coordinator at work.
        a.step(at(43, 1), next(33));
        assert_eq!(a.stats().stale_heartbeats, 1);
        // One that claims a tick three ticks ahead of the clock is refused.
        a.step(at(44, 1), next(47));
        assert_eq!(a.stats().clock_jumps_refused, 1);
        assert_eq!(a.last_tick(), Some(44));
        // Three in a row that agree: the clock was behind, and is set anew.
        a.step(at(45, 1), next(48));
        a.step(at(46, 1), next(49));
        assert_eq!(a.stats().clock_jumps_refused, 2);
        assert_eq!(a.stats().clock_resyncs, 1);
        a.step(at(46, 2), Input::Wake);
        assert_eq!(a.last_tick(), Some(49), "ticks 47 and 48 are skipped, not made up");
    }

    /// Heartbeats that all come half a second late (more than the silence, less than silence and
    /// grace) keep the robot with the coordinator; once they stop, it falls back.
    #[test]
    fn heartbeats_read_too_late_to_count_as_fresh_still_show_the_coordinator_at_work() {
        let mut a = led_for(4);
        for k in 5..=40 {
            let read = at(k + 5, 1);
            a.step(read, Input::Wake);
            a.step(read, heartbeat(k));
        }
        assert!(a.stats().stale_heartbeats > 30, "each one is read too late to be fresh");
        assert!(!a.in_fallback(), "half a second behind is not silence");
        let limit = a.settings().timing.hold_out();
        a.step(at(40, 0) + limit - TICK, Input::Wake);
        assert!(!a.in_fallback(), "the silence counts from the last heartbeat's tick");
        a.step(at(40, 0) + limit + TICK, Input::Wake);
        assert!(a.in_fallback(), "the last word, of tick 40, is now older than the silence allows");
    }

    #[test]
    fn a_plan_read_during_its_start_tick_ends_the_fallback_a_tick_late() {
        let mut a = led_for(3);
        // The coordinator's token goes: fallback at once.
        a.step(at(3, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        assert!(a.in_fallback());
        assert_eq!(a.stats().fallback_entered_unix_ms, vec![unix_ms(at(3, 500))], "stamped when seen");
        // A new coordinator talks: the robot holds where it stands.
        let epoch = EPOCH + 1_000;
        let new_beat = |k: u64| beat(k, epoch, "c2");
        a.step(at(4, 1), Input::CoordinatorToken { zid: "c2".into(), alive: true });
        for k in 4..=8 {
            a.step(at(k, 1), new_beat(k));
        }
        let held = a.pos();
        assert_eq!(a.stats().ticks_in_fallback, 5, "ticks 4 to 8");
        // Window 0 starts at tick 8 and is read 60 ms into it.
        let next = Pos::new(held.x + 1, held.y);
        let plan = |window: u64, start_tick: u64, path: Vec<Pos>| Input::Plan {
            msg: PlanMsg {
                v: WIRE_VERSION,
                robot: 0,
                window,
                epoch,
                coordinator: "c2".into(),
                start_tick,
                path: path.into_iter().map(to_wire_pos).collect(),
            },
            source: None,
        };
        a.step(at(8, 60_000), plan(0, 8, vec![held, next, next]));
        assert_eq!(a.stats().late_plans_taken, 1);
        // Tick 9: back to centralized where it held; tick 10: the plan's first move.
        a.step(at(9, 1), new_beat(9));
        assert!(!a.in_fallback());
        assert_eq!(a.stats().rejoined_unix_ms, vec![unix_ms(at(9, 1))], "stamped at the tick it follows");
        assert_eq!(a.pos(), held);
        a.step(at(10, 1), new_beat(10));
        assert_eq!(a.pos(), next);
        // A plan read a tick after its start is still refused.
        let mut b = led_for(1);
        b.step(at(1, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        b.step(at(2, 1), Input::CoordinatorToken { zid: "c2".into(), alive: true });
        for k in 2..=6 {
            b.step(at(k, 1), new_beat(k));
        }
        let held = b.pos();
        b.step(at(6, 60_000), plan(0, 5, vec![held, held]));
        assert_eq!(b.stats().late_plans_taken, 0);
        assert!(b.stats().plans_ignored >= 1);
    }

    /// Heartbeats read early but not agreeing with each other (a clock taken from a late one,
    /// then jitter) move no clock, and still show the coordinator at work: no fallback.
    #[test]
    fn early_heartbeats_that_do_not_resync_the_clock_still_keep_the_coordinator() {
        let mut a = led_for(4);
        // From tick 5 on the heartbeats claim 3 or 6 ticks more than the agent's clock says.
        for k in 5..=20 {
            let claim = if k % 2 == 0 { k + 3 } else { k + 6 };
            a.step(at(k, 1), Input::Wake);
            a.step(at(k, 2), heartbeat(claim));
        }
        assert!(a.stats().clock_jumps_refused >= 10, "{:?}", a.stats());
        assert_eq!(a.stats().clock_resyncs, 0);
        assert!(!a.in_fallback(), "the coordinator kept talking");
        assert_eq!(a.last_tick(), Some(20), "the clock did not move");
    }

    fn token_asks(out: &[Output]) -> Vec<TokenOwner> {
        out.iter()
            .filter_map(|o| if let Output::AskTokens(owner) = o { Some(*owner) } else { None })
            .collect()
    }

    /// Token puts missed (the links came back after a lease ran out): heartbeats of a
    /// coordinator and states of a known peer that name no token held make the agent ask the
    /// network, once a silence each, and the answers make them count.
    #[test]
    fn messages_naming_no_token_held_ask_for_the_tokens_once_a_silence() {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::PeerToken { robot: 1, zid: "a1".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "a1".into(), alive: false });
        let silence = a.settings().timing.silence;
        assert_eq!(token_asks(&a.step(at(1, 0), heartbeat(1))), vec![TokenOwner::Coordinator]);
        assert!(token_asks(&a.step(at(1, 10), heartbeat(1))).is_empty(), "asked within the silence");
        let peer = |k| Input::PeerState { msg: peer_state(1, k, [5, 5], "a1"), source: None };
        assert_eq!(token_asks(&a.step(at(1, 20), peer(1))), vec![TokenOwner::Robot(1)]);
        let stranger = Input::PeerState { msg: peer_state(9, 1, [6, 6], "x"), source: None };
        assert!(token_asks(&a.step(at(1, 30), stranger)).is_empty(), "robot 9 is no peer known here");
        assert_eq!(token_asks(&a.step(at(1, 0) + silence, heartbeat(4))), vec![TokenOwner::Coordinator]);
        a.step(at(4, 10), Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(at(4, 10), Input::PeerToken { robot: 1, zid: "a1".into(), alive: true });
        let dropped = a.stats().untrusted_dropped;
        assert!(token_asks(&a.step(at(5, 0) + silence, heartbeat(8))).is_empty());
        assert!(token_asks(&a.step(at(5, 10) + silence, peer(8))).is_empty());
        assert_eq!(a.stats().untrusted_dropped, dropped, "the answers made both count");
    }

    /// A peer taken for gone whose own states go on past the loss is back.
    #[test]
    fn a_peer_whose_states_outlive_its_tokens_loss_is_back() {
        let mut a = led_for(3);
        a.step(at(3, 2), Input::PeerToken { robot: 1, zid: "a1".into(), alive: true });
        a.step(at(3, 3), Input::PeerToken { robot: 1, zid: "a1".into(), alive: false });
        let lost = peer(&a, 1).live.lost_tick().expect("dated");
        let direct = |k| Input::PeerState { msg: peer_state(1, k, [5, 5], "a1"), source: None };
        a.step(at(3, 4), direct(lost + 2));
        assert!(!peer(&a, 1).live.alive(), "from the future");
        for k in 4..=lost + 2 {
            a.step(at(k, 1), heartbeat(k));
        }
        a.step(at(lost + 2, 4), direct(lost + 1));
        assert!(!peer(&a, 1).live.alive(), "may have been in flight");
        a.step(at(lost + 2, 5), Input::PeerState { msg: peer_state(1, lost + 2, [5, 5], "x"), source: None });
        assert!(!peer(&a, 1).live.alive(), "another session");
        a.step(at(lost + 2, 6), direct(lost + 2));
        assert!(peer(&a, 1).live.alive() && peer(&a, 1).live.holds("a1"));
    }

    /// The coordinator's token went while it lived on (a put never heard after a lease ran
    /// out): its heartbeats from two ticks past the loss bring it back.
    #[test]
    fn a_coordinator_whose_heartbeats_outlive_its_tokens_loss_is_back() {
        let mut a = led_for(3);
        a.step(at(3, 2), Input::CoordinatorToken { zid: "c".into(), alive: false });
        let dropped = a.stats().untrusted_dropped;
        // Learnt at tick 3: lost from tick 4 on.
        a.step(at(5, 1), heartbeat(5));
        assert_eq!(a.stats().untrusted_dropped, dropped + 1, "may have been in flight");
        a.step(at(6, 1), beat(6, EPOCH, "other"));
        assert_eq!(a.stats().untrusted_dropped, dropped + 2, "another session");
        let out = a.step(at(6, 2), heartbeat(6));
        assert_eq!(a.stats().untrusted_dropped, dropped + 2, "taken");
        assert!(logs(&out).iter().any(|l| l.contains("is back")), "{out:?}");
    }
}

/// The `local` part.
mod local {
    use super::*;

    /// With its coordinator's token up, an agent that hears no one at all (its process starved,
    /// the router backed up) does not take the coordinator's silence for a freeze; it falls back
    /// as soon as it hears a peer while the coordinator stays silent.
    #[test]
    fn the_coordinator_s_silence_counts_only_while_the_fleet_is_heard() {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        for k in 1..=4 {
            a.step(at(k, 1), heartbeat(k));
            a.step(at(k, 2), Input::PeerState { msg: peer_state(1, k, [9, 9], "p1"), source: None });
        }
        let limit = a.settings().timing.hold_out();
        for k in 5..=40 {
            a.step(at(k, 3), Input::Wake);
        }
        assert!(at(40, 3) > at(4, 2) + limit);
        assert!(!a.in_fallback(), "deaf to everyone: the silence says nothing of the coordinator");
        a.step(at(41, 2), Input::PeerState { msg: peer_state(1, 41, [9, 9], "p1"), source: None });
        a.step(at(41, 3), Input::Wake);
        assert!(a.in_fallback(), "the fleet is heard again and the coordinator is still silent");

        // A frozen coordinator among peers that keep talking is found as before.
        let mut b = agent(RegionGrid::off());
        b.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        b.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        for k in 1..=4 {
            b.step(at(k, 1), heartbeat(k));
        }
        let mut fell_back_at = None;
        for k in 1..=40 {
            b.step(at(k, 2), Input::PeerState { msg: peer_state(1, k, [9, 9], "p1"), source: None });
            b.step(at(k, 3), Input::Wake);
            if b.in_fallback() && fell_back_at.is_none() {
                fell_back_at = Some(at(k, 3));
            }
        }
        let fell_back_at = fell_back_at.expect("a frozen coordinator is found");
        assert!(fell_back_at > at(4, 1) + limit && fell_back_at <= at(4, 1) + limit + TICK * 2);
    }

    #[test]
    fn the_fallback_is_announced_before_the_first_local_plan_is_made() {
        let mut a = led_for(3);
        // The coordinator's token goes with nothing committed: the step that sees it says so
        // and plans nothing yet.
        let out = a.step(at(3, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        let modes: Vec<Mode> = out
            .iter()
            .filter_map(|o| match o {
                Output::State(s, _) => Some(s.mode),
                _ => None,
            })
            .collect();
        assert_eq!(modes, vec![Mode::Fallback]);
        assert!(!out.iter().any(|o| matches!(o, Output::Intent(..))), "no plan in that step");
        assert_eq!(a.stats().local_plans, 0);
        // It asks to be woken at once, and that wake-up makes and publishes the plan.
        let now = at(3, 600);
        assert_eq!(a.next_wake(now), now);
        let out = a.step(now, Input::Wake);
        assert_eq!(a.stats().local_plans, 1);
        assert!(out.iter().any(|o| matches!(o, Output::Intent(..))), "the plan goes out");
        assert!(a.next_wake(now) > now, "one plan, once");
    }

    #[test]
    fn a_fallback_that_begins_with_a_tick_loses_no_step_to_the_deferred_plan() {
        let mut a = led_for(3);
        let (before, stalls) = (a.pos(), a.stats().stalls);
        // The token goes just as tick 4 begins: the step announces the fallback and leaves
        // the tick to the wake-up that plans.
        a.step(at(4, 1), Input::CoordinatorToken { zid: "c".into(), alive: false });
        assert!(a.in_fallback());
        assert_eq!(a.pos(), before, "no step before the plan");
        a.step(at(4, 2), Input::Wake);
        assert_eq!(a.stats().local_plans, 1);
        assert_eq!(a.pos().manhattan(before), 1, "tick 4's step is taken along the new plan");
        assert_eq!(a.stats().stalls, stalls, "tick 4 is no stall");
    }

    #[test]
    fn a_robot_in_fallback_holds_as_soon_as_it_hears_a_coordinator() {
        let mut a = led_for(3);
        a.step(at(3, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        for k in 4..=6 {
            a.step(at(k, 1), Input::Wake);
        }
        assert!(a.in_fallback());
        let epoch = EPOCH + 1_000;
        a.step(at(6, 20_000), Input::CoordinatorToken { zid: "c2".into(), alive: true });
        // Its first heartbeat comes in the middle of tick 6: the hold goes out with it, from
        // tick 7 on, where the robot stands.
        let out = a.step(at(6, 40_000), beat(6, epoch, "c2"));
        let holds: Vec<&IntentMsg> = out
            .iter()
            .filter_map(|o| match o {
                Output::Intent(i, _) => Some(i),
                _ => None,
            })
            .collect();
        assert_eq!(holds.len(), 1, "one intent: the hold");
        let here = to_wire_pos(a.pos());
        assert_eq!(holds[0].start_tick, 7);
        assert!(holds[0].path.iter().all(|c| *c == here), "it stays where it is");
        let before = a.pos();
        // It holds past the hold intent's two cells, and its states keep naming that intent, so
        // the coordinator, gathering, still counts it as holding.
        for k in 7..=12 {
            let out = a.step(at(k, 1), beat(k, epoch, "c2"));
            assert_eq!(a.pos(), before, "tick {k}: it stays");
            let named: Vec<Option<u64>> = out
                .iter()
                .filter_map(|o| match o {
                    Output::State(s, _) => Some(s.intent_start),
                    _ => None,
                })
                .collect();
            assert_eq!(named, vec![Some(7)], "tick {k}");
        }
    }

    /// In fallback, intents the robot must yield to come in one after the other within a tick,
    /// each on a cell of its latest intent: it plans anew once in that tick and once more at
    /// the next, not once per intent (a crowd of robots re-planning per message starved the
    /// machine they shared).
    #[test]
    fn a_robot_that_yields_plans_anew_once_a_tick_however_many_intents_it_yields_to() {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for id in 1..=5 {
            a.step(T0, Input::PeerToken { robot: id, zid: format!("p{id}"), alive: true });
        }
        for k in 1..=3 {
            a.step(at(k, 1), heartbeat(k));
        }
        a.step(at(3, 2), Input::CoordinatorToken { zid: "c".into(), alive: false });
        let latest_intent = |out: &[Output]| {
            out.iter().rev().find_map(|o| match o {
                Output::Intent(m, _) => Some(m.clone()),
                _ => None,
            })
        };
        let mut mine = latest_intent(&a.step(at(4, 1), Input::Wake)).expect("a local intent at tick 4");
        assert!(a.in_fallback());
        let solves = |a: &Agent| a.stats().local_plans + a.stats().local_plan_failures;
        let before = solves(&a);
        let mut conflicts = 0;
        for id in 1..=5u32 {
            // A peer holding, since the tick before, on a cell the robot's intent goes through.
            let Some(&cell) = mine.path.get(2) else { break };
            let theirs = IntentMsg {
                v: WIRE_VERSION,
                robot: id,
                start_tick: 3,
                path: vec![cell, cell],
                agent: format!("p{id}"),
                // Higher than the robot's own: the committed rest of a coordinator window.
                priority: Priority::COMMITTED.0,
            };
            conflicts += 1;
            let out = a.step(at(4, 100 + u64::from(id)), Input::PeerIntent { msg: theirs, source: None });
            if let Some(newer) = latest_intent(&out) {
                mine = newer;
            }
        }
        assert!(conflicts >= 2, "the robot's intents were too short to conflict twice");
        assert_eq!(solves(&a) - before, 1, "one plan in tick 4");
        a.step(at(5, 1), Input::Wake);
        assert!(solves(&a) - before <= 2, "at most one more at tick 5");
    }

    /// A robot parked on its goal in a corridor steps into the pocket beside it for a peer that
    /// has to pass, and comes back.
    #[test]
    fn a_parked_robot_steps_aside_for_a_peer_that_has_to_pass() {
        let parked = Pos::new(3, 1);
        let robots = [(Pos::new(0, 1), Pos::new(6, 1)), (parked, parked)];
        let mut agents = fleet_without_coordinator(corridor(7, 3), &robots);
        let cells = run_fleet(&mut agents, 40);
        assert_safe(&corridor(7, 3), &cells);
        assert!(cells[1].contains(&Pos::new(3, 0)), "the parked robot stepped aside: {:?}", cells[1]);
        assert_eq!(agents[0].pos(), Pos::new(6, 1), "the peer passed: {:?}", cells[0]);
        assert_eq!(agents[1].pos(), parked, "the parked robot is back on its goal");
    }

    /// Two robots face each other in a corridor, each waiting for the other to get out of the
    /// way: the one that gives way (the higher id) backs off into the pocket behind it.
    #[test]
    fn a_head_on_wait_in_a_corridor_resolves() {
        let robots = [(Pos::new(2, 1), Pos::new(8, 1)), (Pos::new(3, 1), Pos::new(0, 1))];
        let mut agents = fleet_without_coordinator(corridor(9, 6), &robots);
        let cells = run_fleet(&mut agents, 60);
        assert_safe(&corridor(9, 6), &cells);
        assert_eq!(agents[0].pos(), Pos::new(8, 1), "{:?}", cells[0]);
        assert_eq!(agents[1].pos(), Pos::new(0, 1), "{:?}", cells[1]);
        assert!(cells[1].contains(&Pos::new(6, 0)), "robot 1 gave way in the pocket: {:?}", cells[1]);
    }
}

/// The `area` part.
mod area {
    use super::*;

    #[test]
    fn states_go_on_region_keys_while_the_coordinator_leads_and_the_area_follows_the_robot() {
        let regions = RegionGrid::new(4, 5, 3).unwrap();
        let mut a = agent(regions);
        let out = a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        let first = regions.area(Pos::new(2, 2), 6, 20, 20);
        assert!(out.contains(&Output::Area(first.clone())), "{out:?}");
        assert_eq!(a.area(), first.as_slice());
        let mine = regions.region_of(Pos::new(2, 2));
        for k in 1..=6 {
            let out = a.step(at(k, 1), heartbeat(k));
            let expected = if regions.beacon_at(0, k) { None } else { mine };
            assert_eq!(states(&out), vec![(k, expected)], "tick {k}");
            assert!(!out.iter().any(|o| matches!(o, Output::Area(_))), "the robot did not move");
        }
        // The heartbeats stop: after two ticks every state goes on the plain key.
        let mut late = Vec::new();
        for k in 7..=9 {
            late.extend(states(&a.step(at(k, 1), Input::Wake)));
        }
        assert_eq!(late.last(), Some(&(9, None)), "{late:?}");
        // Regions off: never an area, every state plain.
        let mut off = agent(RegionGrid::off());
        let mut out = off.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for k in 1..=4 {
            out.extend(off.step(at(k, 1), heartbeat(k)));
        }
        assert!(!out.iter().any(|o| matches!(o, Output::Area(_))));
        assert!(states(&out).iter().all(|(_, r)| r.is_none()));
        // Tick 0's idle state, then one a tick.
        assert_eq!(off.stats().plain_states_sent, states(&out).len() as u64);
        assert_eq!(states(&out).len(), 5);
        assert_eq!(off.stats().messages_received, 4);
    }

    /// In fallback the regions stay when the fleet is big enough for the others' staggered
    /// beacons to bring a word every tick (two live peers at each beacon phase): states on the
    /// region's key but for beacons, intents on the region's key. In a smaller fleet, or once
    /// peers are gone, every state is a beacon.
    #[test]
    fn in_fallback_a_big_enough_fleet_keeps_to_its_regions() {
        let regions = RegionGrid::new(4, 5, 3).unwrap();
        let mine = regions.region_of(Pos::new(2, 2));
        let run = |peers: u32| {
            let mut a = agent(regions);
            a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
            for id in 1..=peers {
                a.step(T0, Input::PeerToken { robot: id, zid: format!("p{id}"), alive: true });
            }
            let mut out = Vec::new();
            for k in 1..=3 {
                out.extend(a.step(at(k, 1), heartbeat(k)));
            }
            a.step(
                T0 + TICK * 3 + Duration::from_millis(1),
                Input::CoordinatorToken { zid: "c".into(), alive: false },
            );
            let mut fallback = Vec::new();
            for k in 4..=12 {
                fallback.extend(a.step(at(k, 1), Input::Wake));
            }
            assert!(a.in_fallback());
            fallback
        };
        let big = run(6);
        let sent = states(&big);
        assert_eq!(sent.len(), 9, "{sent:?}");
        for (tick, region) in &sent {
            let expected = if regions.beacon_at(0, *tick) { None } else { mine };
            assert_eq!(*region, expected, "tick {tick}: {sent:?}");
        }
        let intents: Vec<Option<Region>> = big
            .iter()
            .filter_map(|o| match o {
                Output::Intent(_, r) => Some(*r),
                _ => None,
            })
            .collect();
        assert!(!intents.is_empty());
        assert!(intents.iter().all(|r| *r == mine), "{intents:?}");
        // Five peers leave one phase with a single robot: every state a beacon.
        let small = run(5);
        assert!(states(&small).iter().all(|(_, r)| r.is_none()), "{:?}", states(&small));
    }

    /// A peer's token removal that reaches the agent after the token came back leaves the peer
    /// gone; the coordinator's relay of its states from well after the loss brings it back. A
    /// relayed state from before the loss (what a crashed robot leaves) does not.
    #[test]
    fn a_peer_taken_for_gone_is_back_once_the_coordinator_relays_its_later_states() {
        let mut a = agent(RegionGrid::new(4, 5, 3).unwrap());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        for k in 1..=3 {
            a.step(at(k, 1), heartbeat(k));
        }
        // The partition's removal, arriving late: robot 1 is taken for gone at tick 3.
        a.step(at(3, 2), Input::PeerToken { robot: 1, zid: "p1".into(), alive: false });
        assert!(!peer(&a, 1).live.alive());
        let lost = peer(&a, 1).live.lost_tick().expect("the loss is dated");
        for k in 4..=lost + 1 {
            a.step(at(k, 1), heartbeat(k));
            a.step(at(k, 2), relay(k, "c", vec![peer_state(1, k - 1, [9, 9], "p1")]));
        }
        assert!(!peer(&a, 1).live.alive(), "states up to a tick after the loss prove nothing");
        let k = lost + 2;
        a.step(at(k, 1), heartbeat(k));
        a.step(at(k, 2), relay(k, "c", vec![peer_state(1, k, [9, 8], "p1")]));
        assert!(peer(&a, 1).live.alive(), "relayed two ticks after the loss: back");
        assert_eq!((peer(&a, 1).tick, peer(&a, 1).pos), (Some(k), Pos::new(9, 8)));
    }

    /// While the coordinator's relays come, a robot sends no beacon (its states stay on its
    /// region's key), and a far peer known only from the relay is fresh: it blocks nothing it
    /// cannot reach. Without relays the beacons come back. A relay naming another coordinator,
    /// or a state naming no live token of its robot, counts for nothing.
    #[test]
    fn the_coordinators_relay_replaces_the_beacons() {
        let regions = RegionGrid::new(4, 5, 3).unwrap();
        let mut a = agent(regions);
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        a.step(T0, Input::CoordinatorToken { zid: "x".into(), alive: true });
        let mine = regions.region_of(Pos::new(2, 2));
        let mut sent = Vec::new();
        for k in 1..=9 {
            let mut out = a.step(at(k, 1), heartbeat(k));
            // The relay of tick k names robot 1 far off at tick k - 1.
            let far = peer_state(1, k - 1, [15, 15], "p1");
            out.extend(a.step(at(k, 2), relay(k, "c", vec![far])));
            sent.extend(states(&out));
        }
        // Tick 1's state went out before any relay was in; a beacon only at that tick.
        assert!(sent.iter().skip(1).all(|(_, r)| *r == mine), "{sent:?}");
        assert_eq!(a.stats().relayed_states_taken, 9);
        assert_eq!(peer(&a, 1).tick, Some(8), "the relay keeps the far peer fresh");
        // A relay from a coordinator not followed, or naming a dead token, changes nothing.
        a.step(at(9, 3), relay(9, "x", vec![peer_state(1, 9, [15, 14], "p1")]));
        a.step(at(9, 4), relay(9, "c", vec![peer_state(1, 9, [15, 14], "old")]));
        assert_eq!((peer(&a, 1).tick, peer(&a, 1).pos), (Some(8), Pos::new(15, 15)));
        assert_eq!(a.stats().untrusted_dropped, 2);
        // Nothing from the future: a state newer than its relay, or a relay far ahead of the
        // clock, is dropped and would not outrank the true states to come.
        a.step(at(9, 5), relay(9, "c", vec![peer_state(1, 50, [15, 14], "p1")]));
        a.step(at(9, 6), relay(40, "c", vec![peer_state(1, 40, [15, 14], "p1")]));
        assert_eq!((peer(&a, 1).tick, peer(&a, 1).pos), (Some(8), Pos::new(15, 15)));
        assert_eq!(a.stats().messages_dropped, 2);
        // Nor a far-future state heard directly (a stranger with a copied token id).
        let forged = peer_state(1, 60, [15, 14], "p1");
        a.step(at(9, 7), Input::PeerState { msg: forged, source: None });
        assert_eq!((peer(&a, 1).tick, peer(&a, 1).pos), (Some(8), Pos::new(15, 15)));
        assert_eq!(a.stats().messages_dropped, 3);
        // The relays stop: beacons again, at their ticks, once the last relay is two ticks old.
        let mut later = Vec::new();
        for k in 10..=16 {
            later.extend(states(&a.step(at(k, 1), heartbeat(k))));
        }
        let beacons: Vec<u64> = later.iter().filter(|(_, r)| r.is_none()).map(|(t, _)| *t).collect();
        let expected: Vec<u64> = (12..=16).filter(|&t| regions.beacon_at(0, t)).collect();
        assert_eq!(beacons, expected, "{later:?}");
    }

    /// On a long map, the relayed states of a peer far down the map are read only as often as
    /// its region of doubt needs to stay clear of the robot; a near peer's are read every tick.
    #[test]
    fn relayed_states_of_far_peers_are_read_only_when_they_could_matter() {
        let settings =
            AgentSettings { fleet: Vec::new(), ..agent(RegionGrid::new(4, 5, 3).unwrap()).settings };
        let mut a = Agent::new(settings, Arc::new(Grid::open(60, 5)), PlannerConfig::default());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for (robot, zid) in [(1, "p1"), (2, "p2")] {
            a.step(T0, Input::PeerToken { robot, zid: zid.into(), alive: true });
        }
        let (far, near) = (Pos::new(50, 2), Pos::new(6, 2));
        let margin = a.relay_margin();
        let mut far_read = Vec::new();
        for k in 1..=60 {
            a.step(at(k, 1), heartbeat(k));
            let states = vec![peer_state(1, k - 1, [50, 2], "p1"), peer_state(2, k - 1, [6, 2], "p2")];
            a.step(at(k, 2), relay(k, "c", states));
            assert_eq!(peer(&a, 2).tick, Some(k - 1), "the near peer is read every tick");
            let seen = peer(&a, 1).tick.expect("read at the first relay");
            if seen == k - 1 {
                far_read.push(k);
            }
            let doubt = k - seen;
            assert!(u64::from(far.manhattan(a.pos())) >= doubt + margin, "tick {k}: doubt {doubt}");
        }
        assert!(near.manhattan(a.pos()) < 10);
        assert!(far_read.len() > 1 && far_read.len() < 10, "far peer read at {far_read:?}");
        assert_eq!(a.stats().relayed_states_taken, 60 + far_read.len() as u64);
        assert_eq!(a.stats().relayed_states_skipped, 60 - far_read.len() as u64);
    }
}

/// The `peers` part.
mod peers {
    use super::*;

    /// A peer heard only by its beacon (three ticks old) may have come up to three cells
    /// closer: the robot does not step into a cell that near it, and does into one further off.
    #[test]
    fn a_peer_known_from_an_old_beacon_is_avoided_within_its_reach() {
        for (peer_x, moves) in [(6, false), (7, true)] {
            let mut a = agent(RegionGrid::new(4, 5, 3).unwrap());
            a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
            a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
            let mut moved = None;
            for k in 1..=6 {
                let mut out = a.step(at(k, 1), heartbeat(k));
                if k == 2 {
                    let plan = PlanMsg {
                        v: WIRE_VERSION,
                        robot: 0,
                        window: 1,
                        epoch: EPOCH,
                        coordinator: "c".into(),
                        start_tick: 5,
                        path: vec![[2, 2], [3, 2]],
                    };
                    out.extend(a.step(at(k, 2), Input::Plan { msg: plan, source: None }));
                }
                if k == 3 {
                    let beacon = peer_state(1, 3, [peer_x, 2], "p1");
                    out.extend(a.step(at(k, 2), Input::PeerState { msg: beacon, source: None }));
                }
                if k == 6 {
                    // Near the stale peer, the step waits into the tick for its news (none comes).
                    out.extend(a.step(at(k, 60_000), Input::Wake));
                }
                for o in out {
                    if let Output::Moved { tick: 6, from, to, .. } = o {
                        moved = Some(from != to);
                    }
                }
            }
            assert_eq!(moved, Some(moves), "peer at {peer_x},2");
            assert_eq!(a.stats().blocked_moves, u64::from(!moves));
            assert_eq!(a.stats().news_waits, u64::from(!moves));
        }
    }

    /// A robot whose clock runs 1.4 ticks behind its peers' (the fleet's clocks may be two
    /// apart) sends its state of the tick before during their tick: they read it two ticks
    /// old. Parked on its goal beside a robot every step of which lies within two cells of
    /// it, it held that robot up for as long as it stayed there.
    #[test]
    fn a_parked_robot_whose_clock_runs_behind_holds_no_one_up() {
        let grid = Grid::open(6, 3);
        let (start, goal, parked) = (Pos::new(3, 1), Pos::new(0, 1), Pos::new(3, 0));
        let mut agents = fleet_with_clocks(grid.clone(), &[(start, goal), (parked, parked)], &[0, 140]);
        let cells = run_fleet(&mut agents, 30);
        assert_safe(&grid, &cells);
        assert_eq!(agents[1].last_tick(), Some(28), "its clock runs behind");
        assert_eq!(agents[0].pos(), goal, "{:?}", cells[0]);
        assert_eq!(agents[1].pos(), parked);
    }
}

mod epoch_floor {
    use super::*;

    fn plan(epoch: u64, coordinator: &str) -> Input {
        let msg = PlanMsg {
            v: WIRE_VERSION,
            robot: 0,
            window: 1,
            epoch,
            coordinator: coordinator.into(),
            start_tick: 5,
            path: vec![[2, 2], [3, 2]],
        };
        Input::Plan { msg, source: None }
    }

    fn taken(out: &[Output]) -> Vec<u64> {
        out.iter()
            .filter_map(|o| match o {
                Output::EpochTaken(e) => Some(*e),
                _ => None,
            })
            .collect()
    }

    /// An agent restarted with the floor its earlier run left, hearing coordinators "c" (the
    /// older epoch) and "c2".
    fn restarted(floor: u64) -> Agent {
        let settings = AgentSettings { epoch_floor: Some(floor), ..agent(RegionGrid::off()).settings };
        let mut a = Agent::new(settings, Arc::new(Grid::open(20, 20)), PlannerConfig::default());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::CoordinatorToken { zid: "c2".into(), alive: true });
        a
    }

    #[test]
    fn a_floor_refuses_an_older_epochs_heartbeat_and_plan() {
        let newer = EPOCH + 1_000;
        let mut a = restarted(newer);
        let mut out = a.step(at(1, 1), beat(1, EPOCH, "c"));
        out.extend(a.step(at(1, 2), plan(EPOCH, "c")));
        assert_eq!(a.epoch(), None, "the older coordinator is not followed");
        assert_eq!(taken(&out), Vec::<u64>::new());
        assert_eq!((a.stats().epochs_refused, a.stats().plans_ignored), (1, 1));
    }

    #[test]
    fn an_epoch_at_or_above_the_floor_is_taken_and_reported_once() {
        let newer = EPOCH + 1_000;
        let mut a = restarted(newer);
        // The floor's own coordinator may still run: its epoch is taken again.
        let out = a.step(at(1, 1), beat(1, newer, "c2"));
        assert_eq!((a.epoch(), taken(&out)), (Some(newer), vec![newer]));
        let out = a.step(at(2, 1), beat(2, newer, "c2"));
        assert_eq!(taken(&out), Vec::<u64>::new(), "reported when taken, not at every heartbeat");
        // A newer one, first heard by its plan.
        let out = a.step(at(2, 2), plan(newer + 1, "c"));
        assert_eq!((a.epoch(), taken(&out)), (Some(newer + 1), vec![newer + 1]));
    }

    #[test]
    fn with_no_floor_the_first_epoch_is_taken_and_reported() {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        let out = a.step(at(1, 1), heartbeat(1));
        assert_eq!(taken(&out), vec![EPOCH]);
    }
}
