//! Key expressions of one fleet, all under `qfleet/{fleet}/`.
//!
//! A robot's state goes on `robot/{id}/state/{rx}_{ry}` (the region of its cell, see
//! [`crate::regions`]) or, for a beacon and with regions off, on the plain `robot/{id}/state`;
//! agents hear the plain key and the regions of their area, the coordinator every state of
//! every robot on [`FleetKeys::all_states`] (`robot/*/state/**`: `**` also matches no chunk at
//! all, so that is the plain key too). Each state goes out on one key only, so nobody hears it
//! twice. Intents (a robot makes them only in fallback) go the same way: on
//! `robot/{id}/intent/{rx}_{ry}` with regions on, on the plain `robot/{id}/intent` with them
//! off; the coordinator hears both on [`FleetKeys::all_intents`].

use crate::regions::Region;

/// The key expressions of the fleet named `fleet`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FleetKeys {
    prefix: String,
}

impl FleetKeys {
    pub fn new(fleet: &str) -> Self {
        FleetKeys { prefix: format!("qfleet/{fleet}") }
    }

    /// `qfleet/{fleet}`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `robot/{id}/state`: agent -> all, every tick.
    pub fn state(&self, id: u32) -> String {
        format!("{}/robot/{id}/state", self.prefix)
    }

    /// `robot/{id}/state/{rx}_{ry}`: agent -> the agents around it, every tick but beacons.
    pub fn state_in(&self, id: u32, region: Region) -> String {
        format!("{}/robot/{id}/state/{region}", self.prefix)
    }

    /// `robot/*/state`: every robot's plain-key state (beacons, and every state with regions off).
    pub fn plain_states(&self) -> String {
        format!("{}/robot/*/state", self.prefix)
    }

    /// `robot/*/state/{rx}_{ry}`: the states of the robots in one region.
    pub fn region_states(&self, region: Region) -> String {
        format!("{}/robot/*/state/{region}", self.prefix)
    }

    /// `robot/{id}/state/**`: robot `id`'s states on any key.
    pub fn robot_states(&self, id: u32) -> String {
        format!("{}/robot/{id}/state/**", self.prefix)
    }

    /// `robot/*/state/**`: every robot's state, on the plain key or any region's (what the
    /// coordinator hears).
    pub fn all_states(&self) -> String {
        format!("{}/robot/*/state/**", self.prefix)
    }

    /// The region a state key names: `Some(None)` for the plain `robot/{id}/state`,
    /// `Some(Some(r))` for `robot/{id}/state/{r}`, `None` for any other key.
    pub fn state_region(&self, key: &str) -> Option<Option<Region>> {
        match self.robot_key_tail(key, "state")? {
            "" => Some(None),
            tail => Region::parse(tail.strip_prefix('/')?).map(Some),
        }
    }

    /// What follows `robot/{id}/{kind}` in `key` (`""` for the plain key), when `key` is a key
    /// of that kind of a robot of this fleet.
    fn robot_key_tail<'k>(&self, key: &'k str, kind: &str) -> Option<&'k str> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/robot/")?;
        let (id, rest) = rest.split_once('/')?;
        id.parse::<u32>().ok()?;
        rest.strip_prefix(kind)
    }

    /// `robot/{id}/plan`: coordinator -> agent.
    pub fn plan(&self, id: u32) -> String {
        format!("{}/robot/{id}/plan", self.prefix)
    }

    /// `robot/{id}/errand`: coordinator -> agent, in a lifelong run.
    pub fn errand(&self, id: u32) -> String {
        format!("{}/robot/{id}/errand", self.prefix)
    }

    /// `robot/{id}/intent`: an agent in fallback -> its peers.
    pub fn intent(&self, id: u32) -> String {
        format!("{}/robot/{id}/intent", self.prefix)
    }

    /// `robot/{id}/intent/{rx}_{ry}`: an agent in fallback -> the agents around it.
    pub fn intent_in(&self, id: u32, region: Region) -> String {
        format!("{}/robot/{id}/intent/{region}", self.prefix)
    }

    /// `robot/*/intent`: every robot's plain-key intent (with regions off).
    pub fn plain_intents(&self) -> String {
        format!("{}/robot/*/intent", self.prefix)
    }

    /// `robot/*/*/{rx}_{ry}`: the states and the intents of the robots in one region, on one
    /// subscription (an agent declares one per region of its area, and each declaration costs
    /// the router work for every client).
    pub fn region_traffic(&self, region: Region) -> String {
        format!("{}/robot/*/*/{region}", self.prefix)
    }

    /// `robot/*/*/*`: every region's states and intents, on one subscription (a process of many
    /// robots, which would otherwise declare about as many region subscriptions as there are
    /// regions).
    pub fn all_region_traffic(&self) -> String {
        format!("{}/robot/*/*/*", self.prefix)
    }

    /// The region a key of [`Self::all_region_traffic`] names (its last chunk), if it is one.
    pub fn traffic_region(&self, key: &str) -> Option<Region> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/robot/")?;
        let mut chunks = rest.split('/');
        let (_id, _kind, region) = (chunks.next()?, chunks.next()?, chunks.next()?);
        if chunks.next().is_some() {
            return None;
        }
        Region::parse(region)
    }

    /// Whether `key` is an intent key (`robot/{id}/intent` or `robot/{id}/intent/{r}`).
    pub fn is_intent(&self, key: &str) -> bool {
        self.robot_key_tail(key, "intent").is_some_and(|t| t.is_empty() || t.starts_with('/'))
    }

    /// `robot/*/intent/**`: every robot's intent, on the plain key or any region's.
    pub fn all_intents(&self) -> String {
        format!("{}/robot/*/intent/**", self.prefix)
    }

    /// `coordinator/heartbeat`: the coordinator's clock, every tick.
    pub fn heartbeat(&self) -> String {
        format!("{}/coordinator/heartbeat", self.prefix)
    }

    /// The coordinator's relay of every robot's latest state ([`qfleet_common::wire::FleetStatesMsg`]).
    pub fn relayed_states(&self) -> String {
        format!("{}/coordinator/states", self.prefix)
    }

    /// Liveliness token `coordinator/alive/{zid}` of the coordinator whose Zenoh session id is
    /// `zid`: heartbeats and plans name that id, and agents trust only those naming a live token.
    pub fn coordinator_alive(&self, zid: &str) -> String {
        format!("{}/coordinator/alive/{zid}", self.prefix)
    }

    /// `coordinator/alive/*`: every coordinator's liveliness token.
    pub fn all_coordinators_alive(&self) -> String {
        format!("{}/coordinator/alive/*", self.prefix)
    }

    /// The session id in a `coordinator/alive/{zid}` key of this fleet.
    pub fn coordinator_zid<'a>(&self, key: &'a str) -> Option<&'a str> {
        let zid = key.strip_prefix(&self.prefix)?.strip_prefix("/coordinator/alive/")?;
        (!zid.is_empty() && !zid.contains('/')).then_some(zid)
    }

    /// Liveliness token `alive/robot/{id}/{zid}` of robot `id`'s agent, session id `zid`: its
    /// states and intents name that id.
    ///
    /// The tokens live apart from the `robot/{id}/...` message keys on purpose. Zenoh matches a
    /// put on a key no one declared exactly (a region key, say) by walking its resource tree,
    /// level by level, over every child of each matching node; every known token is a node, so
    /// tokens under `robot/` made every state an agent received cost a visit to every robot of
    /// the fleet. Under `alive/` they are walked only by liveliness changes.
    pub fn robot_alive(&self, id: u32, zid: &str) -> String {
        format!("{}/alive/robot/{id}/{zid}", self.prefix)
    }

    /// `alive/robot/{id}/*`: robot `id`'s liveliness tokens (any session's).
    pub fn robot_alive_any(&self, id: u32) -> String {
        format!("{}/alive/robot/{id}/*", self.prefix)
    }

    /// `alive/robot/*/*`: every robot's liveliness token.
    pub fn all_robots_alive(&self) -> String {
        format!("{}/alive/robot/*/*", self.prefix)
    }

    /// The robot id and session id in an `alive/robot/{id}/{zid}` key of this fleet.
    pub fn robot_token<'a>(&self, key: &'a str) -> Option<(u32, &'a str)> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/alive/robot/")?;
        let (id, zid) = rest.split_once('/')?;
        (!zid.is_empty() && !zid.contains('/')).then_some((id.parse().ok()?, zid))
    }

    /// `traffic/{zid}`: the batched states and intents of the agent process of session `zid`
    /// (one of many robots; see `qfleet_common::wire::TrafficMsg`).
    pub fn traffic(&self, zid: &str) -> String {
        format!("{}/traffic/{zid}", self.prefix)
    }

    /// `traffic/*`: every process's batched traffic.
    pub fn all_traffic(&self) -> String {
        format!("{}/traffic/*", self.prefix)
    }

    /// The session id a [`Self::traffic`] key names, if `key` is one.
    pub fn traffic_agent<'a>(&self, key: &'a str) -> Option<&'a str> {
        let zid = key.strip_prefix(&self.prefix)?.strip_prefix("/traffic/")?;
        (!zid.is_empty() && !zid.contains('/')).then_some(zid)
    }

    /// Queryable `map`: the fleet's grid.
    pub fn map(&self) -> String {
        format!("{}/map", self.prefix)
    }

    /// `**`: everything of the fleet (what a recorder subscribes to).
    pub fn everything(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// The robot id in a `.../robot/{id}/...` key of this fleet, if the key is one.
    pub fn robot_id(&self, key: &str) -> Option<u32> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/robot/")?;
        rest.split('/').next()?.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_ids() {
        let k = FleetKeys::new("demo");
        assert_eq!(k.state(3), "qfleet/demo/robot/3/state");
        assert_eq!(k.plan(0), "qfleet/demo/robot/0/plan");
        assert_eq!(k.errand(0), "qfleet/demo/robot/0/errand");
        assert_eq!(k.coordinator_alive("ab12"), "qfleet/demo/coordinator/alive/ab12");
        assert_eq!(k.coordinator_zid("qfleet/demo/coordinator/alive/ab12"), Some("ab12"));
        assert_eq!(k.coordinator_zid("qfleet/demo/coordinator/alive"), None);
        assert_eq!(k.robot_token(&k.robot_alive(4, "ff")), Some((4, "ff")));
        assert_eq!(k.robot_alive(4, "ff"), "qfleet/demo/alive/robot/4/ff");
        assert_eq!(k.robot_token("qfleet/demo/alive/robot/4"), None);
        assert_eq!(k.robot_token("qfleet/demo/alive/robot/4/ff/x"), None);
        assert_eq!(k.robot_token("qfleet/demo/robot/4/alive/ff"), None);
        assert_eq!(k.robot_token("qfleet/demo/robot/4/state"), None);
        assert_eq!(k.robot_id("qfleet/demo/robot/17/intent"), Some(17));
        assert_eq!(k.robot_id("qfleet/demo/robot/x/intent"), None);
        assert_eq!(k.robot_id("qfleet/other/robot/1/state"), None);
        assert_eq!(k.robot_id("qfleet/demo/coordinator/heartbeat"), None);
        assert_eq!(k.traffic("ab12"), "qfleet/demo/traffic/ab12");
        assert_eq!(k.traffic_agent(&k.traffic("ab12")), Some("ab12"));
        for other in ["qfleet/demo/traffic/", "qfleet/demo/traffic/a/b", "qfleet/other/traffic/ab12"] {
            assert_eq!(k.traffic_agent(other), None, "{other}");
        }
    }

    #[test]
    fn region_keys() {
        let k = FleetKeys::new("demo");
        let r = Region { rx: 2, ry: 11 };
        assert_eq!(k.state_in(3, r), "qfleet/demo/robot/3/state/2_11");
        assert_eq!(k.region_states(r), "qfleet/demo/robot/*/state/2_11");
        assert_eq!(k.robot_id(&k.state_in(3, r)), Some(3));
        assert_eq!(k.state_region(&k.state_in(3, r)), Some(Some(r)));
        assert_eq!(k.state_region(&k.state(3)), Some(None));
        for other in [
            "qfleet/demo/robot/3/intent",
            "qfleet/demo/robot/3/state/2",
            "qfleet/demo/robot/3/state/2_1/x",
            "qfleet/demo/robot/x/state",
            "qfleet/demo/robot/3/statex",
        ] {
            assert_eq!(k.state_region(other), None, "{other}");
        }
    }

    /// What the subscriptions rely on, checked with Zenoh's own key-expression logic: `**`
    /// matches zero chunks (the coordinator hears plain-key states), `*` exactly one (agents do
    /// not hear other regions' states on the plain subscription).
    #[test]
    fn subscriptions_match_what_they_should() {
        use zenoh::key_expr::KeyExpr;
        let k = FleetKeys::new("demo");
        let ke = |s: String| KeyExpr::try_from(s).unwrap();
        let (r, other) = (Region { rx: 1, ry: 0 }, Region { rx: 0, ry: 1 });
        let all = ke(k.all_states());
        assert!(all.includes(&ke(k.state(4))));
        assert!(all.includes(&ke(k.state_in(4, r))));
        assert!(!all.intersects(&ke(k.intent(4))));
        let plain = ke(k.plain_states());
        assert!(plain.includes(&ke(k.state(4))));
        assert!(!plain.intersects(&ke(k.state_in(4, r))));
        let region = ke(k.region_states(r));
        assert!(region.includes(&ke(k.state_in(4, r))));
        assert!(!region.intersects(&ke(k.state_in(4, other))));
        assert!(!region.intersects(&ke(k.state(4))));
        assert!(ke(k.everything()).includes(&ke(k.state_in(4, r))));
        // Intents the same way, and never mixed with states.
        let intents = ke(k.all_intents());
        assert!(intents.includes(&ke(k.intent(4))));
        assert!(intents.includes(&ke(k.intent_in(4, r))));
        assert!(!intents.intersects(&ke(k.state_in(4, r))));
        assert!(!all.intersects(&ke(k.intent_in(4, r))));
        let plain = ke(k.plain_intents());
        assert!(plain.includes(&ke(k.intent(4))));
        assert!(!plain.intersects(&ke(k.intent_in(4, r))));
        let region = ke(k.region_traffic(r));
        assert!(region.includes(&ke(k.intent_in(4, r))));
        assert!(region.includes(&ke(k.state_in(4, r))));
        assert!(!region.intersects(&ke(k.intent_in(4, other))));
        assert!(!region.intersects(&ke(k.state_in(4, other))));
        assert!(!region.intersects(&ke(k.intent(4))));
        assert!(!region.intersects(&ke(k.plan(4))));
        assert_eq!(k.robot_id(&k.intent_in(4, r)), Some(4));
        assert!(k.is_intent(&k.intent_in(4, r)) && k.is_intent(&k.intent(4)));
        assert!(!k.is_intent(&k.state_in(4, r)) && !k.is_intent("qfleet/demo/robot/4/intents"));
        // Every region's traffic at once, and nothing else a robot key carries.
        let whole = ke(k.all_region_traffic());
        for key in [k.state_in(4, r), k.intent_in(4, other)] {
            assert!(whole.includes(&ke(key.clone())), "{key}");
            assert!(region.includes(&ke(key.clone())) == (k.traffic_region(&key) == Some(r)), "{key}");
        }
        for key in [k.state(4), k.intent(4), k.plan(4), k.robot_alive(4, "ff")] {
            assert!(!whole.intersects(&ke(key.clone())), "{key}");
            assert_eq!(k.traffic_region(&key), None, "{key}");
        }
        assert_eq!(k.traffic_region("qfleet/demo/robot/4/state/1_0/x"), None);
        assert_eq!(k.traffic_region("qfleet/other/robot/4/state/1_0"), None);
    }
}
