//! Local planning while the coordinator is silent: the single-robot QUBO among the peers.
//!
//! Peers' published intents become space-time obstacles (a peer stays on its intent's last cell
//! once the intent ends, which is how [`SpaceTimeObstacles::add_path`] reads a path); a peer
//! without a current intent is an obstacle on its current cell. Conflicts between intents made
//! at the same moment are settled by [`must_yield`], which both sides evaluate the same way, so
//! exactly one of two conflicting agents re-plans.

use crate::track::Track;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::{PlannerConfig, SpaceTimeObstacles, plan_single};

/// What an agent knows about one peer.
#[derive(Clone, Debug)]
pub struct PeerView {
    pub pos: Pos,
    /// Its intent, when it is in fallback and the intent still runs.
    pub intent: Option<Track>,
}

/// Who re-plans when two intents conflict: the later one, and on a tie the higher robot id
/// (lower id = higher priority).
pub fn must_yield(mine: &Track, my_id: u32, theirs: &Track, their_id: u32) -> bool {
    (mine.start_tick, my_id) > (theirs.start_tick, their_id)
}

/// The peers as obstacles for a plan starting at `tick` (offset 0 = `tick`).
pub fn obstacles(peers: &[PeerView], tick: u64) -> SpaceTimeObstacles {
    let mut obs = SpaceTimeObstacles::new();
    for peer in peers {
        match &peer.intent {
            Some(intent) if intent.end_tick() >= tick => {
                let rest = intent.rest_from(tick);
                let offset = u32::try_from(rest.start_tick - tick).unwrap_or(u32::MAX);
                for t in 0..offset {
                    obs.add_cell(t, peer.pos);
                }
                obs.add_path(offset, &rest.path);
            }
            _ => {
                obs.add_path(0, &[peer.pos]);
            }
        }
    }
    obs
}

/// Plan a local intent from `pos` at `tick`, or `None` when no clear path exists.
pub fn plan_intent(
    grid: &Grid,
    distances: &DistanceCache,
    pos: Pos,
    goal: Pos,
    peers: &[PeerView],
    tick: u64,
    cfg: &PlannerConfig,
) -> Result<Track, String> {
    let obs = obstacles(peers, tick);
    let path = plan_single(grid, distances, pos, goal, &obs, cfg).map_err(|e| e.to_string())?;
    if path.first() != Some(&pos) || !obs.path_is_clear(&path) {
        return Err("the local plan is not clear of the peers".to_string());
    }
    Ok(Track { start_tick: tick, path })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yielding_is_antisymmetric() {
        let a = Track { start_tick: 3, path: vec![] };
        let b = Track { start_tick: 3, path: vec![] };
        assert!(must_yield(&a, 2, &b, 1));
        assert!(!must_yield(&b, 1, &a, 2));
        let late = Track { start_tick: 4, path: vec![] };
        assert!(must_yield(&late, 0, &a, 5));
        assert!(!must_yield(&a, 5, &late, 0));
    }

    #[test]
    fn the_local_plan_avoids_a_peer_crossing() {
        // A 5x3 room; the peer walks along the middle row right to left, we go left to right.
        let grid = Grid::open(5, 3);
        let d = DistanceCache::new();
        let peer_path: Vec<Pos> = (0..5).rev().map(|x| Pos::new(x, 1)).collect();
        let peers =
            [PeerView { pos: Pos::new(4, 1), intent: Some(Track { start_tick: 10, path: peer_path }) }];
        let cfg = PlannerConfig::default();
        let mine = plan_intent(&grid, &d, Pos::new(0, 1), Pos::new(4, 1), &peers, 10, &cfg).unwrap();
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
