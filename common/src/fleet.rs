//! Fleet names: the `{fleet}` level of every key expression (`qfleet/{fleet}/...`).
//!
//! A fleet name is one non-empty key-expression chunk without Zenoh's special characters, so it
//! can neither widen a subscription to other fleets (`*`, `**`, `$*`) nor add levels (`/`), and
//! has no `#` or `?` (reserved for selectors and fragments). [`FleetName`] checks this when it is
//! parsed, from a flag or from a scenario file's `[run] fleet` (with its line).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Characters a fleet name may not contain.
pub const FORBIDDEN: &[char] = &['*', '$', '/', '#', '?'];

/// A checked fleet name.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct FleetName(String);

/// Why a string is not a fleet name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FleetNameError {
    #[error("the fleet name is empty; give one such as `warehouse-1`")]
    Empty,
    #[error(
        "fleet name `{name}` contains `{ch}`; a fleet name is one Zenoh key chunk and may not contain * $ / # ? or whitespace"
    )]
    Forbidden { name: String, ch: char },
}

impl FleetName {
    /// Checks `name`.
    pub fn new(name: impl Into<String>) -> Result<Self, FleetNameError> {
        let name = name.into();
        if name.is_empty() {
            return Err(FleetNameError::Empty);
        }
        if let Some(ch) = name.chars().find(|c| FORBIDDEN.contains(c) || c.is_whitespace()) {
            return Err(FleetNameError::Forbidden { name, ch });
        }
        Ok(FleetName(name))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for FleetName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for FleetName {
    type Err = FleetNameError;

    fn from_str(s: &str) -> Result<Self, FleetNameError> {
        FleetName::new(s)
    }
}

impl TryFrom<String> for FleetName {
    type Error = FleetNameError;

    fn try_from(s: String) -> Result<Self, FleetNameError> {
        FleetName::new(s)
    }
}

impl From<FleetName> for String {
    fn from(name: FleetName) -> String {
        name.0
    }
}

impl std::ops::Deref for FleetName {
    type Target = str;

    fn deref(&self) -> &str {
        &self.0
    }
}

impl AsRef<str> for FleetName {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_names_pass() {
        for name in ["demo", "warehouse-1", "run-12-3", "a.b_c"] {
            assert_eq!(FleetName::new(name).unwrap().as_str(), name);
        }
    }

    #[test]
    fn wildcards_levels_and_empty_names_are_refused() {
        assert_eq!(FleetName::new(""), Err(FleetNameError::Empty));
        for (name, ch) in
            [("a*", '*'), ("**", '*'), ("$*x", '$'), ("a/b", '/'), ("a#", '#'), ("a?b", '?'), ("a b", ' ')]
        {
            let err = FleetName::new(name).unwrap_err();
            assert_eq!(err, FleetNameError::Forbidden { name: name.into(), ch }, "{name}");
            assert!(err.to_string().contains(name));
        }
    }

    #[test]
    fn serde_checks_the_name() {
        assert!(serde_json::from_str::<FleetName>("\"a/b\"").is_err());
        assert_eq!(serde_json::from_str::<FleetName>("\"ok\"").unwrap().as_str(), "ok");
    }
}
