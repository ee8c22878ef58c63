//! The coordinator machine as a whole: states in, heartbeats, relays, errands and windows out.

use super::*;
use qfleet_common::classical::ordered::without_following;
use qfleet_common::grid::Pos;
use qfleet_common::wire::Mode;

fn state(robot: u32, tick: u64, pos: [u32; 2], agent: &str) -> Input {
    let msg = StateMsg {
        v: WIRE_VERSION,
        robot,
        tick,
        pos,
        goal: [9, robot],
        mode: Mode::Centralized,
        plan_window: None,
        agent: agent.into(),
        intent_start: None,
        errand: None,
        errand_done: None,
    };
    Input::State { msg, encoding: Encoding::Bincode, source: None }
}

const TICK: Duration = Duration::from_millis(100);
const T0: Duration = Duration::from_millis(1_700_000_000_000);

/// A coordinator of `n` robots (robot `id` from `(0, id)` to `(9, id)` on a 10 x n grid),
/// started at [`T0`], that expects all of them.
fn coordinator(n: u32) -> Coordinator {
    coordinator_with(n, FleetTiming::with_tick(TICK))
}

/// The same on the given timing.
fn coordinator_with(n: u32, timing: FleetTiming) -> Coordinator {
    let robots: Vec<RobotSpec> = (0..n)
        .map(|id| RobotSpec { id, start: Pos::new(0, id), goal: Pos::new(9, id), start_time: 0 })
        .collect();
    let settings = CoordinatorSettings {
        timing,
        expect: n as usize,
        epoch: 1,
        commit: 2,
        window: 4,
        scenario_robots: robots,
        zid: "c".into(),
    };
    let grid = Arc::new(Grid::open(10, n));
    let fleet = RobotBook::new(0..n, timing.staleness());
    let mut c = Coordinator::new(T0, grid, Arc::new(DistanceCache::new()), fleet, settings);
    // As after the fresh start's warm-up (tested on its own below).
    c.warm_up = WarmUp::Done;
    c
}

fn errand_state(robot: u32, tick: u64, on: Option<u64>, done: Option<u64>) -> Input {
    let Input::State { mut msg, encoding, source } = state(robot, tick, [0, robot], &format!("a{robot}"))
    else {
        unreachable!("state() makes a state")
    };
    (msg.errand, msg.errand_done) = (on, done);
    Input::State { msg, encoding, source }
}

fn errands_sent(out: &[Output]) -> Vec<(u32, u64, u64, String)> {
    out.iter()
        .filter_map(|o| match o {
            Output::Errand { msg, .. } => Some((msg.robot, msg.errand, msg.epoch, msg.coordinator.clone())),
            _ => None,
        })
        .collect()
}

/// The window job among `out`, if the machine asked for one.
fn planned_job(out: Vec<Output>) -> Option<WindowJob> {
    out.into_iter().find_map(|o| if let Output::Plan(job) = o { Some(job) } else { None })
}

fn relays(out: &[Output]) -> Vec<&FleetStatesMsg> {
    out.iter()
        .filter_map(|o| match o {
            Output::Relay { msg, .. } => Some(msg),
            _ => None,
        })
        .collect()
}

/// For each stall in turn (ticks without a wake-up), whether the coordinator of one robot
/// on `timing` started a new epoch after it.
fn new_epoch_after_stalls(timing: FleetTiming, stalls: &[u64]) -> Vec<bool> {
    let mut c = coordinator_with(1, timing);
    c.step(T0, Input::Token { robot: 0, zid: "a0".into(), alive: true });
    c.step(T0, state(0, 0, [0, 0], "a0"));
    let clock = c.clock.expect("the fleet is in: the clock runs");
    let mut tick = 1;
    c.step(clock.start_of(tick), Input::Wake);
    let mut started = Vec::new();
    for stall in stalls {
        let (epoch, epochs) = (c.epoch, c.stats.epochs);
        tick += stall + 1;
        c.step(clock.start_of(tick), Input::Wake);
        started.push(c.epoch > epoch);
        assert_eq!(c.stats.epochs, epochs + u64::from(c.epoch > epoch));
    }
    started
}

fn fallback_state(robot: u32, tick: u64, pos: [u32; 2], intent_start: u64) -> Input {
    let Input::State { mut msg, encoding, source } = state(robot, tick, pos, &format!("a{robot}")) else {
        unreachable!("state() makes a state")
    };
    msg.mode = Mode::Fallback;
    msg.intent_start = Some(intent_start);
    Input::State { msg, encoding, source }
}

fn intent(robot: u32, start_tick: u64, path: &[[u32; 2]]) -> Input {
    let msg = IntentMsg {
        v: WIRE_VERSION,
        robot,
        start_tick,
        path: path.to_vec(),
        agent: format!("a{robot}"),
        priority: 0,
    };
    Input::Intent { msg, source: None }
}

/// The `windows` part.
mod windows {
    use super::*;

    #[test]
    fn a_robot_sent_in_behind_another_waits_a_tick() {
        let p = |x, y| Pos::new(x, y);
        // A train: robot 1 follows robot 0 along a row, robot 2 crosses into a free cell.
        let paths = vec![
            vec![p(2, 0), p(3, 0), p(4, 0)],
            vec![p(1, 0), p(2, 0), p(3, 0)],
            vec![p(0, 2), p(1, 2), p(2, 2)],
        ];
        let done = without_following(&paths, 2);
        assert_eq!(done[0], paths[0]);
        assert_eq!(done[1], [p(1, 0), p(1, 0), p(2, 0)], "waits, then enters the cell left a tick ago");
        assert_eq!(done[2], paths[2]);
        let grid = Grid::open(5, 3);
        assert!(qfleet_common::checker::check_window(&grid, &done).feasible);
        // A rotation of four cannot start: nobody may enter an occupied cell.
        let cycle = vec![
            vec![p(0, 0), p(1, 0)],
            vec![p(1, 0), p(1, 1)],
            vec![p(1, 1), p(0, 1)],
            vec![p(0, 1), p(0, 0)],
        ];
        let still = without_following(&cycle, 1);
        assert!(still.iter().zip(&cycle).all(|(d, c)| d == &[c[0], c[0]]));
        // Two robots sent into one free cell at once: the first in the list enters it.
        let clash = vec![vec![p(0, 0), p(1, 0)], vec![p(2, 0), p(1, 0)]];
        let one = without_following(&clash, 1);
        assert_eq!(one, [vec![p(0, 0), p(1, 0)], vec![p(2, 0), p(2, 0)]]);
    }

    /// A window's planning gets at most [`planning_budget`] from its start, even when its
    /// publish deadline is further off (a fresh start leaves the first window most of a second).
    #[test]
    fn a_window_is_planned_within_its_budget_not_up_to_its_publish_deadline() {
        let mut c = coordinator(2);
        for id in 0..2 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let mut jobs = Vec::new();
        for now in (0..40).map(|k| T0 + Duration::from_millis(10 * k)) {
            let mut out = c.step(now, state(0, 0, [0, 0], "a0"));
            out.extend(c.step(now, state(1, 0, [0, 1], "a1")));
            jobs.extend(out.into_iter().filter_map(|o| match o {
                Output::Plan(job) => Some((now, job)),
                _ => None,
            }));
            if !jobs.is_empty() {
                break;
            }
        }
        let (asked, job) = jobs.first().expect("a window to plan");
        let publish_by = c.clock.expect("running").start_of(job.start_tick) - c.settings.timing.lead;
        assert!(publish_by > *asked + planning_budget(TICK), "the publish deadline is further off");
        assert_eq!(job.deadline, *asked + planning_budget(TICK));
    }
}

/// The `gathering` part.
mod gathering {
    use super::*;

    /// A fresh fleet's coordinator asks for the planner's warm-up once every robot is in, from
    /// where they stand, and sets tick 0 only once it is done; a restarted one, adopting a
    /// running fleet's clock, never asks (its robots wait in fallback).
    #[test]
    fn only_a_fresh_fleet_waits_for_the_planners_warm_up() {
        let mut c = coordinator(2);
        c.warm_up = WarmUp::Cold;
        for id in 0..2 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let mut out = c.step(T0, state(0, 0, [0, 0], "a0"));
        out.extend(c.step(T0, state(1, 0, [3, 1], "a1")));
        let asked: Vec<&Vec<WindowRobot>> = out
            .iter()
            .filter_map(|o| match o {
                Output::WarmUp { robots, budget } if *budget == TICK => Some(robots),
                _ => None,
            })
            .collect();
        assert_eq!(asked.len(), 1, "one warm-up, a tick a pass");
        assert_eq!(
            asked[0].iter().map(|r| (r.id, r.pos)).collect::<Vec<_>>(),
            [(0, Pos::new(0, 0)), (1, Pos::new(3, 1))]
        );
        let out = c.step(T0 + TICK, Input::Wake);
        assert!(
            c.clock.is_none() && !out.iter().any(|o| matches!(o, Output::WarmUp { .. })),
            "waiting for it"
        );
        let done = T0 + TICK * 2;
        c.step(done, Input::WarmedUp);
        let clock = c.clock.expect("warm: the clock is set");
        assert!(
            clock.start_of(0) >= done + TICK * 3,
            "tick 0 leaves the first window its time after the warm-up"
        );

        let mut restarted = coordinator(2);
        restarted.warm_up = WarmUp::Cold;
        let mut out = Vec::new();
        for id in 0..2 {
            out.extend(restarted.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true }));
            out.extend(restarted.step(T0, state(id, 40, [0, id], &format!("a{id}"))));
        }
        out.extend(restarted.step(T0 + TICK * 2, Input::Wake));
        assert!(restarted.next.is_some(), "the running fleet is gathered");
        assert!(!out.iter().any(|o| matches!(o, Output::WarmUp { .. })), "no warm-up after a restart");
    }

    /// A loop that stood still for less than the agents hold out (a starved process) keeps its
    /// epoch and plans; one that stood still for longer (a frozen process) starts a new epoch.
    #[test]
    fn only_a_stall_longer_than_the_agents_hold_out_starts_a_new_epoch() {
        let timing = FleetTiming::with_tick(TICK);
        assert_eq!(timing.hold_out(), TICK * 12);
        // Starved: the loop wakes 8 ticks late; then frozen: 20 ticks without a wake-up.
        assert_eq!(new_epoch_after_stalls(timing, &[8, 20]), [false, true]);
    }

    /// The hold-out is the agents' own, of the fleet's silence: with a silence of 150 ms the
    /// agents give up after 600 ms, so a loop that stood still for 8 ticks was frozen for them
    /// and starts a new epoch (with the default silence it keeps its epoch, above).
    #[test]
    fn the_hold_out_follows_the_fleet_s_silence() {
        let timing = FleetTiming { silence: TICK * 3 / 2, ..FleetTiming::with_tick(TICK) };
        assert_eq!(timing.hold_out(), TICK * 6);
        assert_eq!(new_epoch_after_stalls(timing, &[3, 8]), [false, true]);
    }

    /// A coordinator started while the fleet runs waits for the fleet from its first state on,
    /// not from its own start: on a loaded machine the first state may come seconds after the
    /// process began, and the others soon after it.
    #[test]
    fn a_restarted_coordinator_gathers_from_its_first_state_not_from_its_start() {
        let t0 = T0;
        let mut c = coordinator(3);
        let ms = Duration::from_millis;
        for id in 0..3 {
            c.step(t0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        // The first state comes 2.5 s after the start (the running fleet is at tick 50).
        let first = t0 + ms(2_500);
        c.step(first, state(0, 50, [0, 0], "a0"));
        c.step(first + ms(150), Input::Wake);
        assert!(c.next.is_none(), "a tick and a half after the first state: still gathering");
        c.step(first + ms(200), state(1, 52, [0, 1], "a1"));
        c.step(first + ms(250), state(2, 52, [0, 2], "a2"));
        c.step(first + ms(260), Input::Wake);
        assert!(c.next.is_some(), "the whole fleet is in: planning");
        assert_eq!(c.fleet.active(first + ms(260)).count(), 3);
    }

    /// A coordinator started beside a fleet in fallback beats on the fleet's clock while it
    /// gathers, so its robots hold, and plans once they say they hold (not from the fallback
    /// intents they had, which they leave once they hear it).
    #[test]
    fn a_restarted_coordinator_beats_while_gathering_and_plans_once_its_robots_hold() {
        let mut c = coordinator(2);
        let ms = Duration::from_millis;
        for id in 0..2 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let t = T0 + ms(1_000);
        c.step(t, intent(0, 40, &[[3, 0], [4, 0], [5, 0]]));
        c.step(t, intent(1, 40, &[[3, 1], [4, 1], [5, 1]]));
        let mut out = c.step(t, fallback_state(0, 40, [3, 0], 40));
        out.extend(c.step(t, fallback_state(1, 40, [3, 1], 40)));
        let beat = out.iter().find_map(|o| match o {
            Output::Heartbeat { msg, .. } => Some(msg.tick),
            _ => None,
        });
        assert_eq!(beat, Some(40), "it beats on the fleet's clock from the first states on");
        assert!(c.next.is_none(), "still gathering");
        let t = t + ms(150);
        c.step(t, Input::Wake);
        assert!(c.next.is_none(), "the robots still go by their moving intents: it waits for their holds");
        c.step(t, intent(0, 41, &[[4, 0], [4, 0]]));
        c.step(t, fallback_state(0, 41, [4, 0], 41));
        c.step(t, intent(1, 41, &[[4, 1], [4, 1]]));
        let out = c.step(t, fallback_state(1, 41, [4, 1], 41));
        assert!(c.next.is_some(), "both robots hold: planning");
        // Their cells are known and they stay there: window 0 is planned at once, not once
        // its input tick's states are in (its start is two ticks off).
        let job = planned_job(out).expect("window 0 planned at once");
        assert!(job.start_tick >= 43, "start {}", job.start_tick);
    }

    /// After a restart, while a robot is still missing, each window commits one step, so the
    /// next window (with the robot once it is heard) starts a tick later, not `commit` ticks.
    #[test]
    fn while_robots_are_missing_after_a_restart_windows_commit_one_step() {
        let mut c = coordinator(3);
        let ms = Duration::from_millis;
        for id in 0..3 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let t = T0 + ms(1_000);
        for id in 0..2 {
            c.step(t, state(id, 40, [0, id], &format!("a{id}")));
        }
        let mut job = None;
        for k in 1..=6 {
            let now = t + TICK * k;
            let mut out = Vec::new();
            for id in 0..2 {
                out.extend(c.step(now, state(id, 40 + u64::from(k), [0, id], &format!("a{id}"))));
            }
            out.extend(c.step(now, Input::Wake));
            job = job.or_else(|| planned_job(out));
        }
        let job = job.expect("two of three robots in after the patience: window 0 is planned");
        assert_eq!(job.robots.len(), 2);
        let start = job.start_tick;
        let paths: Vec<Vec<Pos>> =
            job.robots.iter().map(|r| (0..=4).map(|x| Pos::new(r.pos.x + x, r.pos.y)).collect()).collect();
        let outcome = Outcome { paths: Some(paths), ..Outcome::new(job) };
        let clock = c.clock.expect("the fleet's clock");
        c.step(clock.start_of(start) - TICK / 2, Input::Planned(Box::new(outcome)));
        let next = c.next.expect("the next window");
        assert_eq!(next.start_tick, start + 1, "robot 2 is still missing: one step committed (commit is 2)");
    }
}

/// The `errand_sending` part.
mod errand_sending {
    use super::*;

    /// A restarted lifelong coordinator hands out nothing while it gathers, then goes on after
    /// the highest errand id its robots' states name, to the robot that has none, naming its
    /// epoch and session; a robot that finishes its errand gets the next one at once.
    #[test]
    fn a_restarted_coordinator_hands_out_errands_after_the_ids_its_robots_hold() {
        let mut c = coordinator(2);
        let cells = (0..20).map(|i| Pos::new(i % 10, i / 10)).collect();
        c.set_errands(Errands::new(qfleet_common::lifelong::tasks::TaskStream::from_cells(cells, "list")));
        let mut out = Vec::new();
        for id in 0..2 {
            out.extend(c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true }));
        }
        out.extend(c.step(T0, errand_state(0, 40, Some(5), Some(4))));
        out.extend(c.step(T0, errand_state(1, 40, None, Some(7))));
        assert!(errands_sent(&out).is_empty(), "nothing while gathering");
        let mut out = c.step(T0 + TICK * 2, Input::Wake);
        out.extend(c.step(T0 + TICK * 3, Input::Wake));
        let epoch = c.epoch();
        let mut sent = errands_sent(&out);
        assert!(!sent.is_empty(), "errands go out once the fleet runs");
        sent.dedup();
        assert_eq!(
            sent,
            [(1, 8, epoch, "c".to_string())],
            "the same errand, sent again each tick until taken"
        );
        c.step(T0 + TICK * 3 + TICK / 20, errand_state(1, 43, Some(8), Some(7)));
        let out = c.step(T0 + TICK * 3 + TICK / 10, errand_state(0, 43, None, Some(5)));
        assert_eq!(errands_sent(&out), [(0, 9, epoch, "c".to_string())], "at once, not a tick later");
        assert_eq!(c.errands().map(|e| e.skipped_at_start), Some(8));
    }
}

/// The `relay` part.
mod relay {
    use super::*;

    /// Once a tick the coordinator relays every robot's latest state: as soon as the states of
    /// the tick are all in, else a quarter tick after it began; a robot whose token is gone is
    /// left out, so the relay never vouches for where a lost robot stopped.
    #[test]
    fn the_state_relay_goes_out_once_a_tick_when_the_states_are_in() {
        let (tick, t0) = (TICK, T0);
        let mut c = coordinator(2);
        for (id, zid) in [(0, "a0"), (1, "a1")] {
            c.step(t0, Input::Token { robot: id, zid: zid.into(), alive: true });
            c.step(t0, state(id, 0, [0, id], zid));
        }
        let clock = c.clock.expect("the fleet is in: the clock runs");
        let begin = |k: u64| clock.start_of(k);
        // Tick 1 begins: a heartbeat, but the states of tick 1 are not in yet.
        let out = c.step(begin(1) + Duration::from_millis(1), Input::Wake);
        assert!(relays(&out).is_empty(), "{out:?}");
        c.step(begin(1) + Duration::from_millis(2), state(0, 1, [0, 0], "a0"));
        let out = c.step(begin(1) + Duration::from_millis(3), state(1, 1, [0, 1], "a1"));
        let sent = relays(&out);
        assert_eq!(sent.len(), 1, "both states of tick 1 are in");
        assert_eq!((sent[0].tick, sent[0].states.len()), (1, 2));
        assert!(sent[0].states.iter().all(|s| s.tick == 1));
        // Once a tick only.
        let out = c.step(begin(1) + Duration::from_millis(50), Input::Wake);
        assert!(relays(&out).is_empty());
        // Tick 2: robot 1's agent is gone and robot 0's state is late; a quarter tick in, the
        // relay goes with what there is, without robot 1.
        c.step(
            begin(2) + Duration::from_millis(1),
            Input::Token { robot: 1, zid: "a1".into(), alive: false },
        );
        let out = c.step(begin(2) + Duration::from_millis(10), Input::Wake);
        assert!(relays(&out).is_empty());
        let out = c.step(begin(2) + tick / 4, Input::Wake);
        let sent = relays(&out);
        assert_eq!(sent.len(), 1);
        let ids: Vec<(u32, u64)> = sent[0].states.iter().map(|s| (s.robot, s.tick)).collect();
        assert_eq!(ids, vec![(0, 1)]);
        assert_eq!(c.stats().states_relayed, 3);
        // Robot 0's state of tick 2 comes in late: it is relayed once more, alone, at once.
        let out = c.step(begin(2) + tick * 3 / 10, state(0, 2, [1, 0], "a0"));
        let sent = relays(&out);
        assert_eq!(sent.len(), 1, "{out:?}");
        let ids: Vec<(u32, u64)> = sent[0].states.iter().map(|s| (s.robot, s.tick)).collect();
        assert_eq!((sent[0].tick, ids), (2, vec![(0, 2)]));
        let out = c.step(begin(2) + tick * 6 / 10, Input::Wake);
        assert!(relays(&out).is_empty(), "once only");
    }

    /// A state still missing half a tick in is not waited for: the late states there are go.
    #[test]
    fn late_states_are_relayed_once_more_by_half_a_tick() {
        let mut c = coordinator(3);
        for id in 0..3 {
            let zid = format!("a{id}");
            c.step(T0, Input::Token { robot: id, zid: zid.clone(), alive: true });
            c.step(T0, state(id, 0, [0, id], &zid));
        }
        let clock = c.clock.expect("the fleet is in: the clock runs");
        let begin = clock.start_of(1);
        c.step(begin + Duration::from_millis(1), state(0, 1, [0, 0], "a0"));
        let out = c.step(begin + TICK / 4, Input::Wake);
        assert_eq!(relays(&out).len(), 1, "a quarter tick in, without robots 1 and 2");
        let out = c.step(begin + TICK * 3 / 10, state(1, 1, [0, 1], "a1"));
        assert!(relays(&out).is_empty(), "robot 2 may still come");
        let out = c.step(begin + TICK / 2, Input::Wake);
        let sent = relays(&out);
        assert_eq!(sent.len(), 1);
        let ids: Vec<u32> = sent[0].states.iter().map(|s| s.robot).collect();
        assert_eq!(ids, vec![1]);
    }
}

/// The `intake` part.
mod intake {
    use super::*;

    /// 20 000 garbage payloads and states naming no live token over 30 s: every one is
    /// counted, and a handful of log lines say so.
    #[test]
    fn a_flood_of_garbage_costs_counters_not_log_lines() {
        let mut c = coordinator(1);
        c.step(T0, Input::Token { robot: 0, zid: "a0".into(), alive: true });
        let n = 20_000u64;
        let mut lines = 0;
        for i in 0..n {
            let now = T0 + Duration::from_millis(i * 30_000 / n);
            let input = if i % 2 == 0 {
                Input::Dropped(Dropped {
                    key: "qfleet/f/robot/0/state".into(),
                    reason: format!("garbage {i}"),
                })
            } else {
                state(0, 0, [0, 0], "forger")
            };
            lines += c.step(now, input).iter().filter(|o| matches!(o, Output::Log { .. })).count();
        }
        lines += c
            .step(T0 + Duration::from_secs(45), Input::Wake)
            .iter()
            .filter(|o| matches!(o, Output::Log { .. }))
            .count();
        assert_eq!(c.stats.malformed_dropped, n / 2);
        assert_eq!(c.stats.untrusted_dropped, n / 2);
        // Besides the drops' lines (2 kinds, one at once and one per 10 s), the fleet's own.
        assert!(lines <= 2 * 5 + 10, "{lines} log lines");
    }

    /// A robot's token went while it lived on (its link's lease ran out while the
    /// coordinator was frozen, and the put that re-announced it was never processed): its
    /// states of the same session from two ticks past the loss revive it.
    #[test]
    fn a_robot_whose_states_outlive_its_tokens_loss_is_back() {
        let mut c = coordinator(2);
        for (id, zid) in [(0, "a0"), (1, "a1")] {
            c.step(T0, Input::Token { robot: id, zid: zid.into(), alive: true });
            c.step(T0, state(id, 0, [0, id], zid));
        }
        let clock = c.clock.expect("the fleet is in: the clock runs");
        let now = clock.start_of(5) + Duration::from_millis(1);
        c.step(now, Input::Token { robot: 1, zid: "a1".into(), alive: false });
        // Learnt at tick 5: lost from tick 6 on.
        let untrusted = c.stats.untrusted_dropped;
        c.step(now, state(1, 7, [0, 1], "a1"));
        c.step(now, state(1, 8, [0, 1], "other"));
        assert_eq!(c.stats.untrusted_dropped, untrusted + 2, "in flight, or another session");
        let out = c.step(now, state(1, 8, [0, 1], "a1"));
        assert_eq!(c.stats.untrusted_dropped, untrusted + 2, "taken");
        assert!(c.fleet.holds_token(1, "a1"));
        assert!(out.iter().any(|o| matches!(o, Output::Log { message, .. } if message.contains("is back"))));
    }

    /// A robot's token put missed (its link came back after a lease ran out): its states,
    /// refused for naming no live token, make the coordinator ask the network once a silence,
    /// and the answer makes them count again.
    #[test]
    fn states_naming_no_token_held_ask_for_the_robots_tokens_once_a_silence() {
        let mut c = coordinator(2);
        c.step(T0, Input::Token { robot: 0, zid: "a0".into(), alive: true });
        let asks = |out: &[Output]| {
            out.iter()
                .filter_map(|o| if let Output::AskTokens { robot } = o { Some(*robot) } else { None })
                .collect::<Vec<_>>()
        };
        let silence = c.settings.timing.silence;
        assert_eq!(asks(&c.step(T0, state(1, 0, [1, 0], "a1"))), vec![1]);
        assert_eq!(asks(&c.step(T0 + silence / 2, state(1, 0, [1, 0], "a1"))), Vec::<u32>::new());
        assert_eq!(
            asks(&c.step(T0 + silence / 2, state(0, 0, [0, 0], "a0"))),
            Vec::<u32>::new(),
            "robot 0 is trusted"
        );
        assert_eq!(asks(&c.step(T0 + silence, state(1, 0, [1, 0], "a1"))), vec![1]);
        assert_eq!(c.stats.untrusted_dropped, 3);
        c.step(T0 + silence, Input::Token { robot: 1, zid: "a1".into(), alive: true });
        assert!(asks(&c.step(T0 + silence * 3, state(1, 1, [1, 0], "a1"))).is_empty());
        assert_eq!(c.stats.untrusted_dropped, 3, "the answer made robot 1's states count");
        assert!(
            asks(&c.step(T0 + silence * 3, state(7, 1, [1, 0], "x"))).is_empty(),
            "no robot 7 in the fleet"
        );
    }
}

/// The `route` part.
mod route {
    use super::*;
    use crate::serve::pipeline::WindowJob;
    use qfleet_common::planner::WindowRobot;

    fn job(start_tick: u64, cells: &[[u32; 2]]) -> WindowJob {
        let robots = cells
            .iter()
            .enumerate()
            .map(|(id, &[x, y])| WindowRobot {
                id: id as u32,
                pos: Pos::new(x, y),
                goal: Pos::new(9, id as u32),
            })
            .collect();
        WindowJob { window: start_tick, start_tick, robots, statics: Vec::new(), deadline: T0 }
    }

    /// The windows' progress is counted for one set of robots and goals: windows that make no
    /// progress stall, but a new goal (a lifelong fleet's next errand) starts the count again,
    /// so distances to other goals are never compared.
    #[test]
    fn a_new_goal_starts_the_stall_count_again() {
        let mut c = coordinator(2);
        let job = |goal: Pos| WindowJob {
            window: 0,
            start_tick: 0,
            robots: vec![
                WindowRobot { id: 0, pos: Pos::new(0, 0), goal: Pos::new(3, 0) },
                WindowRobot { id: 1, pos: Pos::new(0, 1), goal },
            ],
            statics: Vec::new(),
            deadline: Duration::ZERO,
        };
        let (a, b) = (job(Pos::new(2, 1)), job(Pos::new(3, 1)));
        let stalled: Vec<bool> = (0..STALL_WINDOWS + 1).map(|_| c.stalled(&a)).collect();
        assert_eq!(stalled.last(), Some(&true), "{stalled:?}");
        assert!(!c.stalled(&b), "another goal: counted afresh");
        assert!(!c.stalled(&b));
    }

    #[test]
    fn windows_without_progress_hand_the_fleet_to_a_whole_plan_while_it_keeps_to_it() {
        let mut c = coordinator(2);
        let stuck = job(10, &[[3, 0], [3, 1]]);
        let stalled: Vec<bool> = (0..=STALL_WINDOWS).map(|_| c.stalled(&stuck)).collect();
        assert_eq!(stalled.iter().filter(|s| **s).count(), 1, "{stalled:?}");
        assert_eq!(stalled.last(), Some(&true));
        assert!(c.start_route(&stuck));
        let paths = c.route_window(&stuck).expect("the whole plan's first window");
        assert_eq!(paths.len(), 2);
        assert_eq!((paths[0][0], paths[1][0]), (Pos::new(3, 0), Pos::new(3, 1)));
        let steps = paths[0].len() as u64 - 1;
        assert_eq!(steps, 2, "a window commits its steps");
        // The robots go on along the plan: the next window is its next steps.
        let on = job(10 + steps, &[[paths[0][2].x, paths[0][2].y], [paths[1][2].x, paths[1][2].y]]);
        assert!(c.route_window(&on).is_some());
        // A robot off the plan ends it: windows again, with the stall count reset.
        let off = job(10 + 2 * steps, &[[0, 0], [0, 1]]);
        assert!(c.route_window(&off).is_none());
        assert!(!c.stalled(&off));
    }
}
