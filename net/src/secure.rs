//! The secured mode: mutual TLS between fleet members and Zenoh access control keyed on each
//! member's certificate.
//!
//! Every session of a secured fleet listens and connects over `tls/` only, presents a certificate
//! signed by the fleet CA and accepts only peers that present one too (`enable_mtls`), so a
//! process without fleet credentials cannot open a link at all: it can neither publish nor read.
//! Inside the fleet, Zenoh's `access_control` (default deny) checks every message a member
//! receives against the sender's certificate common name:
//!
//! - `coordinator` may put on `coordinator/**` and on every robot's `plan`, hold the
//!   coordinator liveliness token, and serve queries (the fleet's map);
//! - `robot-{i}` may put on its own `robot/{i}/**` keys (its region keys
//!   `robot/{i}/state/{rx}_{ry}` among them) and hold its token `alive/robot/{i}/*`, never put
//!   on a `plan` or on `coordinator/**`. The rule
//!   is anchored at the fleet prefix: `**/robot/{i}/**` would also let robot `i` put on
//!   `robot/{j}/state/robot/{i}/x`, which the coordinator's `robot/*/state/**` takes for robot
//!   `j`'s state;
//! - `observer` may only read;
//! - every member may declare subscribers, liveliness subscribers and queries on the fleet's keys.
//!
//! So robot 3's credentials cannot forge a heartbeat, a plan or robot 5's state: the receiving
//! member drops it before the application sees it.

use std::path::{Path, PathBuf};

use crate::keys::FleetKeys;

/// Files of one member folder (written by [`crate::credentials::create`], read by
/// [`apply`]).
pub const CA_FILE: &str = "ca.pem";
pub const CERT_FILE: &str = "cert.pem";
pub const KEY_FILE: &str = "key.pem";
pub const ACL_FILE: &str = "acl.json5";

/// One member of a fleet, as its certificate names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Member {
    Coordinator,
    Robot(u32),
    /// Reads the fleet's keys and publishes nothing (recorders, dashboards).
    Observer,
}

impl Member {
    /// The certificate common name (and folder name) of this member.
    pub fn common_name(&self) -> String {
        match self {
            Member::Coordinator => "coordinator".to_string(),
            Member::Robot(id) => format!("robot-{id}"),
            Member::Observer => "observer".to_string(),
        }
    }
}

/// The members of one fleet, from which the access-control policy is derived.
#[derive(Clone, Debug)]
pub struct FleetPolicy {
    pub fleet: String,
    pub robots: Vec<u32>,
}

const READ_MESSAGES: [&str; 5] =
    ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query", "reply"];
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];
const WRITE_MESSAGES: [&str; 3] = ["put", "delete", "liveliness_token"];

impl FleetPolicy {
    /// Coordinator, every robot, then the observer.
    pub fn members(&self) -> Vec<Member> {
        let mut members = vec![Member::Coordinator];
        members.extend(self.robots.iter().map(|&id| Member::Robot(id)));
        members.push(Member::Observer);
        members
    }

    /// The `access_control` section every member of the fleet loads, as JSON5 (JSON, in fact).
    pub fn acl_json5(&self) -> String {
        let keys = FleetKeys::new(&self.fleet);
        let prefix = keys.prefix();
        let everything = format!("{prefix}/**");
        let mut rules = vec![
            rule("read", "allow", &READ_MESSAGES, std::slice::from_ref(&everything), "ingress"),
            rule("send", "allow", &ALL_MESSAGES, std::slice::from_ref(&everything), "egress"),
            rule(
                "coordinator-writes",
                "allow",
                &WRITE_MESSAGES,
                &[format!("{prefix}/coordinator/**"), format!("{prefix}/**/plan")],
                "ingress",
            ),
            rule(
                "coordinator-serves",
                "allow",
                &["declare_queryable"],
                std::slice::from_ref(&everything),
                "ingress",
            ),
            rule(
                "robots-never-plan",
                "deny",
                &WRITE_MESSAGES,
                &[format!("{prefix}/coordinator/**"), format!("{prefix}/**/plan")],
                "ingress",
            ),
        ];
        let mut subjects = Vec::new();
        let mut policies = Vec::new();
        for member in self.members() {
            let cn = member.common_name();
            subjects.push(serde_json::json!({ "id": cn, "cert_common_names": [cn] }));
            let mut member_rules = vec!["read".to_string(), "send".to_string()];
            match member {
                Member::Coordinator => {
                    member_rules.push("coordinator-writes".into());
                    member_rules.push("coordinator-serves".into());
                }
                Member::Robot(id) => {
                    let own = format!("robot-{id}-writes");
                    rules.push(rule(
                        &own,
                        "allow",
                        &WRITE_MESSAGES,
                        &[format!("{prefix}/robot/{id}/**"), keys.robot_alive(id, "*")],
                        "ingress",
                    ));
                    member_rules.push(own);
                    member_rules.push("robots-never-plan".into());
                }
                Member::Observer => {}
            }
            policies.push(serde_json::json!({ "id": cn, "rules": member_rules, "subjects": [cn] }));
        }
        let acl = serde_json::json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        });
        serde_json::to_string_pretty(&acl).unwrap_or_default()
    }
}

fn rule(
    id: &str,
    permission: &str,
    messages: &[&str],
    key_exprs: &[String],
    flow: &str,
) -> serde_json::Value {
    serde_json::json!({
        "id": id,
        "permission": permission,
        "messages": messages,
        "key_exprs": key_exprs,
        "flows": [flow],
    })
}

/// Why a member folder could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SecureError {
    #[error(
        "secured mode: {path} is missing or unreadable ({reason}); create member folders with `qfleet-scenario credentials`"
    )]
    Missing { path: String, reason: String },
    #[error("secured mode: invalid setting {key}: {reason}")]
    Setting { key: String, reason: String },
}

/// Turn `config` into a secured member's configuration from its folder: TLS endpoints only, the
/// member's certificate and key, the fleet CA, mutual authentication and the fleet's policy.
pub fn apply(config: &mut zenoh::Config, member_dir: &Path) -> Result<(), SecureError> {
    let missing = |path: &Path, e: std::io::Error| SecureError::Missing {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let file = |name: &str| -> Result<PathBuf, SecureError> {
        let path = member_dir.join(name);
        std::fs::metadata(&path).map_err(|e| missing(&path, e))?;
        Ok(path)
    };
    let (ca, cert, key) = (file(CA_FILE)?, file(CERT_FILE)?, file(KEY_FILE)?);
    // The policy is read once, straight away: Zenoh takes it as a value, not a path.
    let acl_path = member_dir.join(ACL_FILE);
    let acl = std::fs::read_to_string(&acl_path).map_err(|e| missing(&acl_path, e))?;
    let path_value = |p: &Path| format!("{:?}", p.display().to_string());
    let settings = [
        ("transport/link/tls/root_ca_certificate", path_value(&ca)),
        ("transport/link/tls/listen_certificate", path_value(&cert)),
        ("transport/link/tls/listen_private_key", path_value(&key)),
        ("transport/link/tls/connect_certificate", path_value(&cert)),
        ("transport/link/tls/connect_private_key", path_value(&key)),
        ("transport/link/tls/enable_mtls", "true".to_string()),
        ("transport/link/tls/verify_name_on_connect", "true".to_string()),
        ("access_control", acl),
    ];
    for (key, value) in settings {
        config
            .insert_json5(key, &value)
            .map_err(|e| SecureError::Setting { key: key.to_string(), reason: e.to_string() })?;
    }
    Ok(())
}

/// The TLS form of an endpoint: `tcp/HOST:PORT` becomes `tls/HOST:PORT`; others are kept.
pub fn tls_endpoint(endpoint: &str) -> String {
    match endpoint.strip_prefix("tcp/") {
        Some(rest) => format!("tls/{rest}"),
        None => endpoint.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_parses_as_zenoh_access_control() {
        let policy = FleetPolicy { fleet: "f".into(), robots: vec![0, 7] };
        let mut config = zenoh::Config::default();
        config.insert_json5("access_control", &policy.acl_json5()).unwrap();
        let json = policy.acl_json5();
        assert!(json.contains("\"qfleet/f/robot/7/**\""), "{json}");
        assert!(json.contains("\"qfleet/f/alive/robot/7/*\""), "robot 7 may hold its token: {json}");
        assert!(json.contains("\"default_permission\": \"deny\""), "{json}");
    }

    #[test]
    fn endpoints_become_tls() {
        assert_eq!(tls_endpoint("tcp/127.0.0.1:1"), "tls/127.0.0.1:1");
        assert_eq!(tls_endpoint("tls/127.0.0.1:1"), "tls/127.0.0.1:1");
    }
}
