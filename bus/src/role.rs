//! The three loop processes, by role.

use std::fmt;
use std::str::FromStr;

/// A loop process's role: what it does in the loop, and the name it has on the
/// command line, in fault specs, in reports and as its executable.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    Plant,
    Estimator,
    Controller,
}

impl Role {
    /// Every role, in loop order; `Role::ALL[r.index()] == r`.
    pub const ALL: [Role; 3] = [Role::Plant, Role::Estimator, Role::Controller];

    /// The name on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Estimator => "estimator",
            Role::Controller => "controller",
        }
    }

    /// The role's position in [`Role::ALL`]: the index of its entry in a per-role
    /// array (`[T; 3]`).
    pub fn index(self) -> usize {
        match self {
            Role::Plant => 0,
            Role::Estimator => 1,
            Role::Controller => 2,
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Shows the name as a quoted string (`"estimator"`), as the role was shown when it
/// was one: the fault reports (`faults_applied`, `kills_and_freezes`) print
/// a fault's debug text, and the supervisor finds the fault that ended a process by
/// its quoted name in that text.
impl fmt::Debug for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

/// A name that is not a role's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("role `{value}` is not plant, estimator or controller")]
pub struct UnknownRole {
    /// The name given.
    pub value: String,
}

/// A role is its name in every report and file.
impl serde::Serialize for Role {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for Role {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

impl FromStr for Role {
    type Err = UnknownRole;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Role::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| UnknownRole {
                value: s.to_owned(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_read_back_and_index_the_list_of_roles() {
        for (i, role) in Role::ALL.into_iter().enumerate() {
            assert_eq!(role.index(), i);
            assert_eq!(role.as_str().parse::<Role>(), Ok(role));
            assert_eq!(role.to_string(), role.as_str());
        }
        assert_eq!(format!("{:?}", Role::Estimator), "\"estimator\"");
    }

    #[test]
    fn an_unknown_name_is_named_with_the_accepted_ones() {
        let e = "pilot".parse::<Role>().expect_err("not a role");
        assert_eq!(e.value, "pilot");
        assert_eq!(
            e.to_string(),
            "role `pilot` is not plant, estimator or controller"
        );
        // Names are exact: no case folding, no padding.
        assert!("Plant".parse::<Role>().is_err());
        assert!(" plant".parse::<Role>().is_err());
    }
}
