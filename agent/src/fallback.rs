//! Local planning while the coordinator is silent: the single-robot QUBO among the peers.
//!
//! Peers' published intents become space-time obstacles; a peer without a current intent is an
//! obstacle on its current cell. A robot plans around its peers first ([`Passing::Around`]);
//! when that gets it nowhere (or it gives way to a higher intent and finds no way round), it
//! plans through the peers that give way to it ([`Passing::Through`]), which then step aside.
//! Robots that give way to no one (stopped, unheard of, following the coordinator) are always
//! obstacles where they stand. Who gives way to whom is [`crate::priority`]'s rule, which both
//! sides evaluate the same way.

use crate::priority::Priority;
use crate::track::Track;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::{PlannerConfig, SpaceTimeObstacles, plan_single};

/// Ticks a peer that gives way is still counted where it stands: the time it takes to hear the
/// intent that needs its cell, plan a way out and step aside (it hears the intent in the tick
/// it was made, plans at its next tick and moves at the one after).
pub const MAKE_WAY_TICKS: u32 = 2;

/// What an agent knows about one peer.
#[derive(Clone, Debug)]
pub struct PeerView {
    pub pos: Pos,
    /// Its intent, when it is in fallback and the intent still runs.
    pub intent: Option<Track>,
    /// The priority its intent was made with.
    pub priority: Priority,
    /// It is in fallback, alive and freshly heard from, so it steps aside for a higher intent
    /// that needs its cell, and for any intent once it stands idle (at its goal, or at the end
    /// of its intent).
    pub makes_way: bool,
    /// The robot planning gives way to its intent: it keeps off each cell of it from the tick
    /// the peer can be there until the intent has ended, rather than slip back in behind the
    /// peer, which would meet it again as soon as the peer is held up for a tick.
    pub pushes: bool,
}

/// How a plan treats the peers that give way ([`PeerView::makes_way`]).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Passing {
    /// Around every peer: where it stands, where its intent takes it, and there for good once
    /// the intent ends (what a robot plans first: no one has to move for it).
    Around,
    /// Through the peers that give way to a plan of this priority: they count only where they
    /// stand, for [`MAKE_WAY_TICKS`], as do idle ones; the end of a higher intent counts only
    /// as long. The other peers' higher intents are taken as `held_up` ticks late: the robot
    /// planning may itself be what holds them up, when it stands in their way with robots
    /// behind it that have to move first (a queue in a corridor moves one robot a tick, from
    /// its front).
    Through { priority: Priority, held_up: u32 },
}

/// The peers as obstacles for a plan starting at `tick` (offset 0 = `tick`).
pub fn obstacles(peers: &[PeerView], tick: u64, passing: Passing) -> SpaceTimeObstacles {
    let mut obs = SpaceTimeObstacles::new();
    for peer in peers {
        let running = peer.intent.as_ref().filter(|i| i.end_tick() >= tick);
        let (pushed, held_up) = match passing {
            Passing::Through { priority, held_up } if peer.makes_way => (peer.priority < priority, held_up),
            _ => (false, 0),
        };
        let leaves = peer.makes_way && passing != Passing::Around;
        match running {
            Some(intent) if !pushed => {
                let rest = intent.rest_from(tick);
                let offset =
                    u32::try_from(rest.start_tick - tick).unwrap_or(u32::MAX).saturating_add(held_up);
                for t in 0..offset {
                    obs.add_cell(t, peer.pos);
                }
                if peer.pushes {
                    keep_off(&mut obs, offset, &rest.path);
                } else if leaves {
                    obs.add_path_then_leave(offset, &rest.path, MAKE_WAY_TICKS);
                } else {
                    obs.add_path(offset, &rest.path);
                }
            }
            _ if leaves => {
                obs.add_path_then_leave(0, &[peer.pos], MAKE_WAY_TICKS);
            }
            _ => {
                obs.add_path(0, &[peer.pos]);
            }
        }
    }
    obs
}

/// A pushing peer's path from `offset` on: each cell taken from the tick the peer gets there
/// until [`MAKE_WAY_TICKS`] after its end.
fn keep_off(obs: &mut SpaceTimeObstacles, offset: u32, path: &[Pos]) {
    obs.add_path_then_leave(offset, path, MAKE_WAY_TICKS);
    let end = offset + path.len() as u32 + MAKE_WAY_TICKS;
    for (i, &cell) in path.iter().enumerate() {
        for t in offset + i as u32..end {
            obs.add_cell(t, cell);
        }
    }
}

/// A peer's intent takes `cell` at some tick from `tick + 1` to `tick + horizon`.
pub fn intent_needs(intent: &Track, cell: Pos, tick: u64, horizon: u64) -> bool {
    (tick + 1..=tick + horizon).any(|t| intent.cell_at(t) == Some(cell))
}

/// Plan a local intent from `pos` at `tick` clear of `obs`, or why there is none.
pub fn plan_intent(
    (grid, distances): (&Grid, &DistanceCache),
    pos: Pos,
    goal: Pos,
    obs: &SpaceTimeObstacles,
    tick: u64,
    cfg: &PlannerConfig,
) -> Result<Track, String> {
    let path = plan_single(grid, distances, pos, goal, obs, cfg).map_err(|e| e.to_string())?;
    if path.first() != Some(&pos) || !obs.path_is_clear(&path) {
        return Err("the local plan is not clear of the peers".to_string());
    }
    Ok(Track { start_tick: tick, path })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_local_plan_avoids_a_peer_crossing() {
        // A 5x3 room; the peer walks along the middle row right to left, we go left to right.
        let grid = Grid::open(5, 3);
        let d = DistanceCache::new();
        let peer_path: Vec<Pos> = (0..5).rev().map(|x| Pos::new(x, 1)).collect();
        let peers = [PeerView {
            pos: Pos::new(4, 1),
            intent: Some(Track { start_tick: 10, path: peer_path }),
            priority: Priority::AT_GOAL,
            makes_way: false,
            pushes: false,
        }];
        let cfg = PlannerConfig::default();
        let obs = obstacles(&peers, 10, Passing::Around);
        let mine = plan_intent((&grid, &d), Pos::new(0, 1), Pos::new(4, 1), &obs, 10, &cfg).unwrap();
        assert_eq!(mine.path[0], Pos::new(0, 1));
        assert_eq!(mine.start_tick, 10);
        // Checked with the plan checker, not with the obstacle code that made it: both robots
        // from tick 10 on, the peer waiting at its intent's end as obstacles say it does.
        let theirs: Vec<Pos> = peers[0].intent.as_ref().unwrap().path.clone();
        let len = mine.path.len().max(theirs.len());
        let pad = |p: &[Pos]| -> Vec<Pos> {
            let mut p = p.to_vec();
            let last = *p.last().unwrap();
            p.resize(len, last);
            p
        };
        let report = qfleet_common::checker::check_window(&grid, &[pad(&mine.path), pad(&theirs)]);
        assert!(report.feasible, "{}", report.summary(5));
        // And the checker does see the conflict of the naive straight path.
        let straight: Vec<Pos> = (0..5).map(|x| Pos::new(x, 1)).collect();
        let naive = qfleet_common::checker::check_window(&grid, &[pad(&straight), pad(&theirs)]);
        assert!(!naive.feasible);
    }
}
