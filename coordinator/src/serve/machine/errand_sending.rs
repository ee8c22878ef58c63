//! A lifelong fleet's errands going out: the next errand to every robot that has none, as
//! soon as the fleet runs (or, after a restart, once it has learnt what its robots hold).

use super::{Coordinator, Output, Phase};
use qfleet_common::wire::{Encoding, ErrandMsg, WIRE_VERSION, to_wire_pos};
use std::time::Duration;

/// Ticks of running after which a lifelong fleet's errands go out even though some robot
/// expected was not heard (its agent is gone, or starts late).
pub const ERRAND_LEARN_TICKS: u64 = 5;

impl Coordinator {
    /// While running, a lifelong fleet's errands: the next one to each robot that has none, as
    /// soon as its state shows it, and once a tick again each one its robot's state does not
    /// name yet. Nothing goes out until the errand book has heard every robot expected (or the
    /// fleet has run a few ticks without some), so a restarted coordinator goes on after the
    /// ids its robots hold.
    pub(super) fn send_errands(&mut self, now: Duration) {
        let (Some(tick), true) = (self.last_heartbeat, self.phase == Phase::Running) else { return };
        if self.errands.is_none() {
            return;
        }
        let resend = self.errands_sent.is_none_or(|t| t < tick);
        self.errands_sent = Some(tick);
        let since = *self.running_since.get_or_insert(tick);
        let mut active: Vec<(u32, Encoding)> = self.fleet.active(now).map(|r| (r.id, r.encoding)).collect();
        active.sort_by_key(|a| a.0);
        let expected: Vec<u32> =
            self.settings.scenario_robots.iter().filter(|r| r.start_time <= tick).map(|r| r.id).collect();
        let Some(errands) = &mut self.errands else { return };
        if !errands.learn(&expected, tick >= since + ERRAND_LEARN_TICKS) {
            return;
        }
        let ids: Vec<u32> = active.iter().map(|a| a.0).collect();
        for (robot, sent) in errands.due(tick, &ids, resend) {
            let encoding = active.iter().find(|a| a.0 == robot).map_or(Encoding::Bincode, |a| a.1);
            let msg = ErrandMsg {
                v: WIRE_VERSION,
                robot,
                errand: sent.errand.id,
                cell: to_wire_pos(sent.errand.cell),
                tick: sent.tick,
                epoch: self.epoch,
                coordinator: self.settings.zid.clone(),
            };
            self.stats.messages_sent += 1;
            self.out.push(Output::Errand { msg, encoding });
        }
        self.stats.errands_handed = errands.handed;
        self.stats.errands_sent = errands.sends;
        self.stats.errands_returned = errands.returned_count;
        self.stats.errands_skipped_at_start = errands.skipped_at_start;
        self.stats.errands_resumed = errands.resumed;
        self.stats.errands_deferred = errands.deferred;
        self.stats.errands_held = errands.held();
    }
}
