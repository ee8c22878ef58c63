//! What an agent knows of the coordinators: the one it follows (its epoch and session), their
//! liveliness tokens, the last heartbeat, and the two rules read from them.
//!
//! - **Trust.** A heartbeat, plan or errand counts only when it names a coordinator whose
//!   liveliness token `coordinator/alive/{zid}` is up (and, where the transport reports the
//!   sender's session id, it is that one). A new epoch must be newer than the last and not
//!   further than [`EPOCH_AHEAD`] in the future of the agent's own clock, and never below the
//!   floor the agent was started with (the newest epoch an earlier run of it took, kept on
//!   disk): a restarted agent must not follow a coordinator its peers have left behind.
//! - **Silence.** The coordinator counts as gone as soon as its token is (its process or its
//!   link is gone, and nothing it sends is trusted any more), or when heartbeats have stopped
//!   for the fleet's hold-out ([`FleetTiming::hold_out`]: silence plus a bounded grace) while
//!   the token stays (a frozen process), and only while the agent hears someone else (a deaf
//!   agent stands). A loaded machine that delays heartbeats therefore causes no fallback.

use super::clock_sync::ClockSync;
use qfleet_common::protocol::{FleetTiming, Liveness};
use std::time::Duration;

/// How far ahead of the agent's own clock a new epoch may be (epochs default to unix ms).
pub const EPOCH_AHEAD: Duration = Duration::from_secs(60);

/// The coordinator an agent follows, and the tokens of every coordinator it hears.
#[derive(Clone, Debug, Default)]
pub struct CoordinatorWatch {
    /// The newest epoch accepted.
    epoch: Option<u64>,
    /// No epoch below this one is taken: the newest an earlier run of this agent took. It
    /// keeps no other state across a restart, and without it the restarted agent followed an
    /// older coordinator that its peers (which had not restarted) refuse for good.
    floor: Option<u64>,
    /// The session of the coordinator the accepted epoch belongs to.
    coordinator: Option<String>,
    /// The coordinators' live tokens (any coordinator's session), by the trust rule.
    tokens: Liveness,
    /// When the followed coordinator's last heartbeat was read (or, read late, sent).
    last_heartbeat: Option<Duration>,
}

impl CoordinatorWatch {
    /// A watch that never takes an epoch below `floor`.
    pub fn with_floor(floor: Option<u64>) -> Self {
        CoordinatorWatch { floor, ..CoordinatorWatch::default() }
    }

    pub fn epoch(&self) -> Option<u64> {
        self.epoch
    }

    /// The followed coordinator's session, if any.
    pub fn followed(&self) -> Option<&str> {
        self.coordinator.as_deref()
    }

    /// A message of `coordinator` in `epoch` is of the coordinator followed, in its epoch.
    pub fn follows(&self, coordinator: &str, epoch: u64) -> bool {
        self.followed() == Some(coordinator) && self.epoch == Some(epoch)
    }

    pub fn last_heartbeat(&self) -> Option<Duration> {
        self.last_heartbeat
    }

    /// The followed coordinator's token is up.
    pub fn token_up(&self) -> bool {
        self.coordinator.as_ref().is_some_and(|z| self.tokens.holds(z))
    }

    /// A coordinator's token of session `zid` appeared or went, at the agent's tick `tick`
    /// (if its clock runs).
    pub fn set_token(&mut self, zid: &str, alive: bool, tick: Option<u64>) {
        self.tokens.set_token(zid, alive, tick);
    }

    /// A heartbeat of session `zid` and tick `tick` came after every coordinator's token went:
    /// revived if it outlived the loss (the revival rule,
    /// [`qfleet_common::protocol::Liveness::outlived_by`]); whether it was.
    pub fn revive_if_outlived(&mut self, zid: &str, tick: u64, source: Option<&str>) -> bool {
        source.is_none_or(|s| s == zid) && self.tokens.revive_if_outlived(zid, tick)
    }

    /// A heartbeat, plan or errand naming session `named` (sent from `source`, where the
    /// transport says) comes from a coordinator with a live token.
    pub fn trusted(&self, named: &str, source: Option<&str>) -> bool {
        self.tokens.vouches_for(named, source)
    }

    /// An epoch from a trusted coordinator, read at `now`: true when it may be taken (not older
    /// than the current one nor below the floor, not absurdly far in the future).
    pub fn epoch_acceptable(&self, now: Duration, epoch: u64) -> bool {
        if self.floor.is_some_and(|floor| epoch < floor) {
            return false;
        }
        let limit = (now + EPOCH_AHEAD).as_millis() as u64;
        match self.epoch {
            Some(e) if epoch < e => false,
            Some(e) if epoch == e => true,
            _ => epoch <= limit,
        }
    }

    /// Follow `coordinator` in `epoch` from now on.
    pub fn take_epoch(&mut self, epoch: u64, coordinator: &str) {
        self.epoch = Some(epoch);
        self.coordinator = Some(coordinator.to_string());
    }

    /// A heartbeat of the followed coordinator was read at `now`.
    pub fn heard(&mut self, now: Duration) {
        self.last_heartbeat = Some(now);
    }

    /// The followed coordinator's word, read too late to be fresh, was sent at `sent`: the
    /// last heartbeat moves up to then at most.
    pub fn heard_sent_at(&mut self, sent: Duration) {
        self.last_heartbeat = Some(self.last_heartbeat.map_or(sent, |hb| hb.max(sent)));
    }

    /// A heartbeat came within two ticks of the start of tick `last_tick`.
    pub fn heartbeat_fresh(&self, sync: &ClockSync, last_tick: Option<u64>, tick: Duration) -> bool {
        match (self.last_heartbeat, sync.clock(), last_tick) {
            (Some(hb), Some(clock), Some(t)) => clock.start_of(t) <= hb + tick * 2,
            _ => false,
        }
    }

    /// Heartbeats of the followed coordinator come (fresh, its token up).
    pub fn talking(&self, sync: &ClockSync, last_tick: Option<u64>, tick: Duration) -> bool {
        self.heartbeat_fresh(sync, last_tick, tick) && self.token_up()
    }

    /// Why the coordinator counts as silent at `now`, if it does. `hears_the_fleet` tells
    /// whether the agent hears anyone else: only then does a long silence with the token up
    /// count (see the module's rules).
    pub fn silence(
        &self,
        now: Duration,
        timing: &FleetTiming,
        sync: &ClockSync,
        hears_the_fleet: impl FnOnce() -> bool,
    ) -> Option<String> {
        match (self.last_heartbeat, sync.clock()) {
            // Its token gone, the coordinator is gone by Zenoh's own word (its session closed or
            // cut off): nothing it sends counts any more, so waiting for its silence would only
            // delay the fallback. Its token up, only a long silence says it is frozen.
            (Some(_), _) if !self.token_up() => Some("its liveliness token is gone".into()),
            (Some(hb), _) => {
                let quiet = now.saturating_sub(hb);
                (quiet > timing.hold_out() && hears_the_fleet())
                    .then(|| format!("no heartbeat for {} ms", quiet.as_millis()))
            }
            (None, Some(clock)) if sync.runs_from_origin() => {
                let silent =
                    now.saturating_sub(clock.start_of(0)) > timing.silence && clock.tick_at(now).is_some();
                silent.then(|| "no heartbeat since the clock's origin".into())
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: Duration = Duration::from_millis(100);
    const T0: Duration = Duration::from_millis(1_700_000_000_000);
    const EPOCH: u64 = 1_700_000_000_000;

    fn timing() -> FleetTiming {
        FleetTiming::with_tick(TICK)
    }

    fn following(zid: &str) -> (CoordinatorWatch, ClockSync) {
        let mut watch = CoordinatorWatch::default();
        watch.set_token(zid, true, None);
        watch.take_epoch(EPOCH, zid);
        watch.heard(T0);
        let mut sync = ClockSync::new(None, TICK);
        sync.observe(T0, EPOCH, true, timing().silence);
        (watch, sync)
    }

    #[test]
    fn only_a_coordinator_with_a_live_token_is_trusted() {
        let mut watch = CoordinatorWatch::default();
        assert!(!watch.trusted("c1", None));
        watch.set_token("c1", true, None);
        assert!(watch.trusted("c1", None));
        assert!(watch.trusted("c1", Some("c1")));
        assert!(!watch.trusted("c1", Some("stranger")));
        assert!(!watch.trusted("c2", None));
        watch.set_token("c1", false, Some(5));
        assert!(!watch.trusted("c1", None));
    }

    #[test]
    fn epochs_go_forward_and_not_far_into_the_future() {
        let (watch, _) = following("c1");
        assert!(watch.epoch_acceptable(T0, EPOCH));
        assert!(!watch.epoch_acceptable(T0, EPOCH - 1));
        assert!(watch.epoch_acceptable(T0, EPOCH + 1000));
        let too_far = (T0 + EPOCH_AHEAD).as_millis() as u64 + 1;
        assert!(!watch.epoch_acceptable(T0, too_far));
    }

    #[test]
    fn no_epoch_below_the_floor_is_taken() {
        let watch = CoordinatorWatch::with_floor(Some(EPOCH));
        assert!(!watch.epoch_acceptable(T0, EPOCH - 1));
        assert!(watch.epoch_acceptable(T0, EPOCH), "the floor's own epoch: its coordinator may live on");
        assert!(watch.epoch_acceptable(T0, EPOCH + 1));
        assert_eq!(watch.epoch(), None, "a floor is not an epoch followed");
    }

    #[test]
    fn a_gone_token_is_silence_at_once() {
        let (mut watch, sync) = following("c1");
        assert_eq!(watch.silence(T0 + TICK, &timing(), &sync, || true), None);
        watch.set_token("c1", false, Some(5));
        let why = watch.silence(T0 + TICK, &timing(), &sync, || true);
        assert_eq!(why.as_deref(), Some("its liveliness token is gone"));
    }

    #[test]
    fn a_frozen_coordinator_is_silent_after_the_hold_out_only_while_the_fleet_is_heard() {
        let (watch, sync) = following("c1");
        let timing = timing();
        let before = T0 + timing.hold_out();
        let after = before + Duration::from_millis(1);
        assert_eq!(watch.silence(before, &timing, &sync, || true), None);
        assert_eq!(watch.silence(after, &timing, &sync, || false), None, "a deaf agent stands");
        assert!(
            watch.silence(after, &timing, &sync, || true).is_some_and(|w| w.starts_with("no heartbeat for"))
        );
    }

    #[test]
    fn a_word_read_late_counts_from_when_it_was_sent() {
        let (mut watch, sync) = following("c1");
        watch.heard_sent_at(T0 - TICK);
        assert_eq!(watch.last_heartbeat(), Some(T0), "never moves the last heartbeat back");
        watch.heard_sent_at(T0 + TICK * 3);
        assert_eq!(watch.last_heartbeat(), Some(T0 + TICK * 3));
        assert!(watch.heartbeat_fresh(&sync, Some(5), TICK));
        assert!(!watch.heartbeat_fresh(&sync, Some(6), TICK));
        assert!(watch.talking(&sync, Some(5), TICK));
    }

    #[test]
    fn a_clock_from_the_command_line_with_no_heartbeat_falls_silent_after_the_silence() {
        let watch = CoordinatorWatch::default();
        let sync = ClockSync::new(Some(EPOCH), TICK);
        let timing = timing();
        assert_eq!(watch.silence(T0 + timing.silence, &timing, &sync, || true), None);
        let why = watch.silence(T0 + timing.silence + TICK, &timing, &sync, || true);
        assert_eq!(why.as_deref(), Some("no heartbeat since the clock's origin"));
    }
}
