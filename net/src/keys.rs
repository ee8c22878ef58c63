//! Key expressions of one fleet, all under `qfleet/{fleet}/`.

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

    /// `robot/*/state`: every robot's state.
    pub fn all_states(&self) -> String {
        format!("{}/robot/*/state", self.prefix)
    }

    /// `robot/{id}/plan`: coordinator -> agent.
    pub fn plan(&self, id: u32) -> String {
        format!("{}/robot/{id}/plan", self.prefix)
    }

    /// `robot/{id}/intent`: an agent in fallback -> its peers.
    pub fn intent(&self, id: u32) -> String {
        format!("{}/robot/{id}/intent", self.prefix)
    }

    /// `robot/*/intent`: every robot's intent.
    pub fn all_intents(&self) -> String {
        format!("{}/robot/*/intent", self.prefix)
    }

    /// `coordinator/heartbeat`: the coordinator's clock, every tick.
    pub fn heartbeat(&self) -> String {
        format!("{}/coordinator/heartbeat", self.prefix)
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

    /// Liveliness token `robot/{id}/alive/{zid}` of robot `id`'s agent, session id `zid`: its
    /// states and intents name that id.
    pub fn robot_alive(&self, id: u32, zid: &str) -> String {
        format!("{}/robot/{id}/alive/{zid}", self.prefix)
    }

    /// `robot/*/alive/*`: every robot's liveliness token.
    pub fn all_robots_alive(&self) -> String {
        format!("{}/robot/*/alive/*", self.prefix)
    }

    /// The robot id and session id in a `robot/{id}/alive/{zid}` key of this fleet.
    pub fn robot_token<'a>(&self, key: &'a str) -> Option<(u32, &'a str)> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/robot/")?;
        let (id, rest) = rest.split_once('/')?;
        let zid = rest.strip_prefix("alive/")?;
        (!zid.is_empty() && !zid.contains('/')).then_some((id.parse().ok()?, zid))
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
        assert_eq!(k.coordinator_alive("ab12"), "qfleet/demo/coordinator/alive/ab12");
        assert_eq!(k.coordinator_zid("qfleet/demo/coordinator/alive/ab12"), Some("ab12"));
        assert_eq!(k.coordinator_zid("qfleet/demo/coordinator/alive"), None);
        assert_eq!(k.robot_token(&k.robot_alive(4, "ff")), Some((4, "ff")));
        assert_eq!(k.robot_token("qfleet/demo/robot/4/alive"), None);
        assert_eq!(k.robot_token("qfleet/demo/robot/4/state"), None);
        assert_eq!(k.robot_id("qfleet/demo/robot/17/intent"), Some(17));
        assert_eq!(k.robot_id("qfleet/demo/robot/x/intent"), None);
        assert_eq!(k.robot_id("qfleet/other/robot/1/state"), None);
        assert_eq!(k.robot_id("qfleet/demo/coordinator/heartbeat"), None);
    }
}
